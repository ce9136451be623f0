import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.integrators import rk4_period
from quadilc.plant.mixer import allocate, input_from_forces, rotor_forces
from quadilc.plant.params import QuadrotorParams

P = QuadrotorParams.paper()
QUAD = Quadrotor(P)


def test_paper_values():
    p = QuadrotorParams.paper()
    assert (p.mass, p.arm_length, p.Ix, p.Iy, p.Iz, p.gravity) == (
        0.8, 0.12, 0.04212, 0.04212, 0.08255, 9.8)
    assert p.min_rotor_thrust == 0.0
    assert p.max_rotor_thrust == pytest.approx(2.5 * 0.8 * 9.8 / 4)
    lit = QuadrotorParams.paper_literal()
    assert not lit.has_rotor_limits and lit.mass == 0.8


def test_hover_equilibrium_derivative_is_zero():
    assert np.allclose(QUAD.derivatives(np.zeros(12), QUAD.hover_input()), 0.0)


def test_free_fall_and_disturbance_sign():
    xd = QUAD.derivatives(np.zeros(12), np.zeros(4))
    assert xd[8] == pytest.approx(-9.8)
    d = np.array([0.8, 0, 0, 0.04212, 0, 0])
    xd = QUAD.derivatives(np.zeros(12), QUAD.hover_input(), d)
    assert xd[6] == pytest.approx(-1.0)  # -d/m
    assert xd[9] == pytest.approx(-1.0)  # -d/I


def test_force_equations_match_the_paper():
    rng = np.random.default_rng(0)
    x = rng.normal(size=12)
    u = np.array([9.0, 0.3, -0.2, 0.05])
    phi, th, psi = x[3:6]
    m = P.mass
    xd = QUAD.derivatives(x, u)
    assert xd[6] == pytest.approx((math.cos(phi) * math.sin(th) * math.cos(psi)
                                   + math.sin(phi) * math.sin(psi)) * u[0] / m)
    assert xd[7] == pytest.approx((math.cos(phi) * math.sin(th) * math.sin(psi)
                                   - math.sin(phi) * math.cos(psi)) * u[0] / m)
    assert xd[8] == pytest.approx(math.cos(phi) * math.cos(th) * u[0] / m - 9.8)


def test_gyroscopic_coupling_signs():
    # roll rate and yaw rate: theta_ddot = (Iz - Ix) p r / Iy > 0 since Iz > Ix
    x = np.zeros(12)
    x[9], x[11] = 1.0, 1.0
    xd = QUAD.derivatives(x, QUAD.hover_input())
    assert xd[10] == pytest.approx((P.Iz - P.Ix) / P.Iy)
    assert xd[10] > 0
    x = np.zeros(12)
    x[10], x[11] = 1.0, 1.0  # phi_ddot = (Iy - Iz) q r / Ix < 0
    assert QUAD.derivatives(x, QUAD.hover_input())[9] == pytest.approx((P.Iy - P.Iz) / P.Ix)


def test_batch_equals_loop():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 3, 12))
    u = rng.normal(size=(4, 3, 4)) + [8, 0, 0, 0]
    d = rng.normal(size=(3, 6))
    batch = QUAD.derivatives(x, u, d)
    for i in range(4):
        for j in range(3):
            assert np.array_equal(batch[i, j], QUAD.derivatives(x[i, j], u[i, j], d[j]))


def test_mixer_round_trip_and_priority_allocation():
    u = np.array([8.0, 0.4, -0.3, 0.02])
    assert np.allclose(input_from_forces(rotor_forces(u, P), P), u)
    # a roll demand beyond authority: thrust kept, roll scaled, every rotor within limits
    greedy = np.array([P.weight, 20.0, 0.0, 0.0])
    out = allocate(greedy, P)
    f = rotor_forces(out, P)
    assert out[0] == pytest.approx(P.weight)
    assert 0 < out[1] < 20.0
    assert np.all(f >= -1e-12) and np.all(f <= P.max_rotor_thrust + 1e-12)


def _rhs(t, x, u):
    return QUAD.derivatives(x, u, np.zeros(6))


def test_rk4_agrees_with_solve_ivp():
    x0 = np.zeros(12)
    x0[3:6] = [0.1, -0.05, 0.2]
    x0[9:12] = [0.3, -0.2, 0.1]
    u = np.array([8.2, 0.05, -0.03, 0.001])
    x, rotor = x0, rotor_forces(u, P)
    for _ in range(100):  # 1 s, 10 ms periods, 1 ms steps
        x, rotor = rk4_period(P, x, rotor, u, np.zeros((21, 6)), 0.001)
    ref = solve_ivp(_rhs, (0, 1.0), x0, args=(u,), rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.max(np.abs(x - ref)) < 1e-9


def test_rk4_reads_the_disturbance_at_stage_times():
    # a force ramp d_x = t: exact x(t) = -t^3 / (6 m); RK4 integrates a cubic exactly
    grid = np.arange(21) * 0.0005
    d = np.zeros((21, 6))
    d[:, 0] = grid
    x, _ = rk4_period(P, np.zeros(12), np.full(4, P.weight / 4), QUAD.hover_input(), d, 0.001)
    assert x[0] == pytest.approx(-(0.01 ** 3) / (6 * P.mass), rel=1e-9)


def test_motor_lag_delays_the_thrust():
    lagged = QuadrotorParams(motor_time_constant=0.05)
    u = np.array([2 * lagged.weight, 0, 0, 0])
    x, rotor = rk4_period(lagged, np.zeros(12), np.full(4, lagged.weight / 4), u,
                          np.zeros((21, 6)), 0.001)
    expected = lagged.weight / 4 * (2 - math.exp(-0.01 / 0.05))
    assert rotor[0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("field,value", [("mass", 0.0), ("Ix", -1.0), ("arm_length", math.nan),
                                         ("gravity", math.inf), ("motor_time_constant", -0.1)])
def test_invalid_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        QuadrotorParams(**{field: value})


def test_wrong_shapes_name_the_argument():
    with pytest.raises(ValueError, match="state"):
        QUAD.derivatives(np.zeros(11), QUAD.hover_input())
    with pytest.raises(ValueError, match="u"):
        QUAD.derivatives(np.zeros(12), np.zeros(3))
    with pytest.raises(ValueError, match="thrust_to_weight"):
        QuadrotorParams.paper(thrust_to_weight=0.9)
