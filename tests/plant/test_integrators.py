"""The paper model's RK4 period against a fine-step reference of the same physics."""

from dataclasses import replace

import numpy as np
from scipy.integrate import solve_ivp

from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.integrators import rk4_period
from quadilc.plant.mixer import input_from_forces, rotor_forces
from quadilc.plant.params import QuadrotorParams


def _lagged_reference(params, x0, f0, u, period):
    """x and rotor forces after ``period`` s: the 12-state plus four first-order rotors."""
    quad = Quadrotor(params)
    target = np.clip(rotor_forces(u, params), params.min_rotor_thrust, params.max_rotor_thrust)
    tau = params.motor_time_constant

    def rhs(t, z):
        f = z[12:]
        return np.concatenate([quad.derivatives(z[:12], input_from_forces(f, params)),
                               (target - f) / tau])

    z = solve_ivp(rhs, (0, period), np.concatenate([x0, f0]), method="DOP853",
                  rtol=1e-12, atol=1e-12).y[:, -1]
    return z[:12], z[12:]


def test_rk4_with_motor_lag_matches_a_fine_step_reference_over_one_period():
    params = replace(QuadrotorParams.paper(), motor_time_constant=0.02)
    x0 = np.zeros(12)
    x0[3:6] = [0.1, -0.05, 0.3]
    x0[6:12] = [0.5, -0.2, 0.1, 0.2, -0.1, 0.05]
    f0 = np.full(4, params.weight / 4)
    # a climb with roll, pitch and yaw moments; every target inside the rotor range
    u = np.array([1.6 * params.weight, 0.2, -0.15, 0.01])
    assert np.all(rotor_forces(u, params) < params.max_rotor_thrust)
    x, f = rk4_period(params, x0, f0, u, np.zeros((21, 6)), 0.001)  # 10 ms, ten RK4 steps
    x_ref, f_ref = _lagged_reference(params, x0, f0, u, 0.01)
    assert np.allclose(f, f_ref, rtol=0, atol=1e-9)
    # RK4 at 1 ms is accurate to far better than a part in a million of what changed
    change = np.abs(x_ref - x0)
    assert np.all(np.abs(x - x_ref) <= 1e-6 * change + 1e-12), np.abs(x - x_ref) / change


def test_reset_then_observe_gives_back_the_state_and_rotor_forces():
    from quadilc.plant.dynamics import paper_plant
    from quadilc.plant.integrators import observe, reset

    plant = paper_plant(QuadrotorParams.paper())
    state12 = np.arange(1.0, 13.0) / 7.0
    forces = np.array([1.0, 2.0, 3.0, 4.0])
    x, act, out = np.full(12, np.nan), np.full(4, np.nan), np.full(12, np.nan)
    reset(plant, x, act, state12, forces)
    observe(plant, x, out)
    assert np.array_equal(out, state12) and np.array_equal(act, forces)
