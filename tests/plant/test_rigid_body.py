"""The rigid-body plant: physics checks of its own, the paper plant where they must agree, and
RotorPy 3.0.0's Multirotor (skipped when RotorPy is not installed)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadilc.plant import integrators
from quadilc.plant.dynamics import Quadrotor, paper_plant
from quadilc.plant.mixer import mixer_matrix
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rigid_body import (
    LOOP_STATE_DIM,
    ROTORPY_GRAVITY,
    RigidBodyParams,
    RigidBodyPlant,
    RigidBodyQuadrotor,
    body_rates,
    layout_geometry,
    paper_state_to_rigid,
    rigid_state_to_paper,
)
from quadilc.plant.rotations import body_rates as body_rates_of_euler
from quadilc.plant.rotations import euler_rates

PAPER = QuadrotorParams.paper()
RB = RigidBodyParams.from_quadrotor(PAPER, motor_time_constant=0.03)
QUAD = RigidBodyQuadrotor(RB)
# drag off and instantaneous rotors: the physics the paper model has
RB_IDEAL = RigidBodyParams.from_quadrotor(PAPER, aerodynamics=False)
IDEAL = RigidBodyQuadrotor(RB_IDEAL)


def random_state(rng: np.random.Generator, p: RigidBodyParams, speed: float = 3.0,
                 rate: float = 1.0, tilt: float | None = None) -> np.ndarray:
    """A state with velocity ~speed m/s, body rates ~rate rad/s, rotors inside their range."""
    x = np.empty(17)
    x[:3] = rng.normal(size=3)
    x[3:6] = rng.normal(size=3) * speed
    if tilt is None:
        x[6:10] = Rotation.random(random_state=rng).as_quat()
    else:
        x[6:10] = Rotation.from_euler("ZYX", rng.uniform(-tilt, tilt, 3)).as_quat()
    x[10:13] = rng.normal(size=3) * rate
    lo, hi = p.rotor_speed_min, p.rotor_speed_max
    x[13:] = lo + (hi - lo) * rng.uniform(0.3, 0.9, 4)
    return x


def random_input(rng: np.random.Generator, p: RigidBodyParams) -> np.ndarray:
    """Thrust 0.7..1.5 weight, moments giving angular accelerations of ~20 rad/s²."""
    w = p.mass * p.gravity
    return np.array([w * rng.uniform(0.7, 1.5),
                     rng.normal() * 20.0 * p.Ixx / p.input_arm_length,
                     rng.normal() * 20.0 * p.Iyy / p.input_arm_length,
                     rng.normal() * 5.0 * p.Izz])


# ---------------------------------------------------------------------- parameters
def test_paper_builder_matches_the_rotor_force_limits_and_mixer():
    assert RB.min_rotor_thrust == pytest.approx(PAPER.min_rotor_thrust, abs=1e-15)
    assert RB.max_rotor_thrust == pytest.approx(PAPER.max_rotor_thrust, rel=1e-14)
    assert RB.torque_coefficient / RB.thrust_coefficient == pytest.approx(
        PAPER.yaw_moment_coefficient, rel=1e-14)
    assert (RB.mass, RB.Ixx, RB.Iyy, RB.Izz, RB.gravity) == (
        PAPER.mass, PAPER.Ix, PAPER.Iy, PAPER.Iz, PAPER.gravity)
    assert (RB.rotor_positions, RB.rotor_directions) == layout_geometry("plus", 0.12)
    # the + layout allocates exactly as the paper's mixer
    assert np.allclose(RB.input_mixer, mixer_matrix(PAPER.yaw_moment_coefficient),
                       rtol=0, atol=1e-12)
    lifted = dataclasses.replace(PAPER, min_rotor_thrust=0.5)
    rb = RigidBodyParams.from_quadrotor(lifted)
    assert rb.min_rotor_thrust == pytest.approx(0.5, rel=1e-12)


def test_x_layout_mixer():
    rb = RigidBodyParams.from_quadrotor(PAPER, layout="x")
    a = PAPER.arm_length / math.sqrt(2.0)
    f = np.array([1.0, 2.0, 3.0, 4.5])
    u = rb.input_mixer @ f
    k = PAPER.yaw_moment_coefficient
    l_arm = PAPER.arm_length
    assert u[0] == pytest.approx(f.sum())
    assert u[1] * l_arm == pytest.approx(a * (f[0] - f[1] - f[2] + f[3]))
    assert u[2] * l_arm == pytest.approx(a * (f[2] + f[3] - f[0] - f[1]))
    assert u[3] == pytest.approx(k * (f[0] - f[1] + f[2] - f[3]))
    plant = RigidBodyQuadrotor(rb.without_aerodynamics())
    # allocation inverts the mixer inside the limits
    w = plant.rotor_speed_command(u)
    assert np.allclose(rb.thrust_coefficient * w**2, f, rtol=1e-12)


def test_parameter_errors_name_the_field():
    with pytest.raises(ValueError, match="max_rotor_thrust"):
        RigidBodyParams.from_quadrotor(QuadrotorParams.paper_literal())
    with pytest.raises(ValueError, match="min_rotor_thrust"):
        RigidBodyParams.from_quadrotor(dataclasses.replace(PAPER, min_rotor_thrust=-1.0))
    with pytest.raises(ValueError, match="layout"):
        RigidBodyParams.from_quadrotor(PAPER, layout="h")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mass"):
        dataclasses.replace(RB, mass=-1.0)
    with pytest.raises(ValueError, match="rotor_speed_max"):
        dataclasses.replace(RB, rotor_speed_max=100.0)  # cannot lift the weight
    with pytest.raises(ValueError, match="rotor_directions"):
        dataclasses.replace(RB, rotor_directions=(1.0, 1.0, 0.5, 1.0))
    with pytest.raises(ValueError, match="rotor_positions"):
        dataclasses.replace(RB, rotor_positions=((0.1, 0, 0),) * 4)  # singular allocation
    with pytest.raises(ValueError, match="Ixy"):
        dataclasses.replace(RB, Ixy=1.0)
    with pytest.raises(ValueError, match="motor_time_constant"):
        RB_IDEAL.to_rotorpy()


def test_rotorpy_dictionary_round_trip():
    back = RigidBodyParams.from_rotorpy(RB.to_rotorpy(), input_arm_length=RB.input_arm_length,
                                        gravity=RB.gravity)
    assert back == RB
    with pytest.raises(ValueError, match="k_eta"):
        d = RB.to_rotorpy()
        del d["k_eta"]
        RigidBodyParams.from_rotorpy(d)


# ---------------------------------------------------------------------- physics
def test_hover_is_an_equilibrium():
    x = QUAD.hover_state(np.array([1.0, -2.0, 3.0]), yaw=0.7)
    xd = QUAD.derivatives(x, x[13:])
    assert np.max(np.abs(xd)) < 1e-12
    hover_u = np.array([RB.mass * RB.gravity, 0.0, 0.0, 0.0])
    y = x
    for _ in range(100):  # 1 s
        y, applied = QUAD.advance(y, hover_u, 0.001, 10)
    assert np.allclose(applied, hover_u, atol=1e-12)
    assert np.max(np.abs(y - x)) < 1e-9


def test_free_fall():
    x = IDEAL.hover_state()
    x[3:6] = [1.0, -0.5, 0.0]
    xd = IDEAL.derivatives(x, np.zeros(4))
    # rotors still at hover speed in the state: thrust balances weight at the first instant
    assert np.allclose(xd[3:6], 0.0, atol=1e-12)
    y, applied = IDEAL.advance(x, np.zeros(4), 0.001, 500)  # rotors cut instantly (tau = 0)
    assert np.allclose(applied, 0.0)
    t = 0.5
    assert np.allclose(y[:3], [t * 1.0, -0.5 * t, -0.5 * RB.gravity * t**2], atol=1e-12)
    assert np.allclose(y[3:6], [1.0, -0.5, -RB.gravity * t], atol=1e-12)
    # with aerodynamics, frame drag slows the fall
    aero = RigidBodyQuadrotor(dataclasses.replace(RB, motor_time_constant=0.0))
    ya, _ = aero.advance(x, np.zeros(4), 0.001, 500)
    assert -RB.gravity * t < ya[5] < 0.0


def test_disturbance_enters_as_world_force_and_body_torque():
    rng = np.random.default_rng(3)
    x = random_state(rng, RB)
    d = np.array([0.3, -0.2, 0.5, 0.01, -0.02, 0.03])
    delta = QUAD.derivatives(x, x[13:], d) - QUAD.derivatives(x, x[13:])
    assert np.allclose(delta[3:6], -d[:3] / RB.mass, rtol=1e-12, atol=1e-14)
    assert np.allclose(delta[10:13], np.linalg.solve(RB.inertia, -d[3:]), rtol=1e-10,
                       atol=1e-14)
    assert np.all(delta[[0, 1, 2, 6, 7, 8, 9, 13, 14, 15, 16]] == 0.0)


def test_rotor_speed_lag_is_exact_first_order():
    x = QUAD.hover_state()
    u = np.array([1.3 * RB.mass * RB.gravity, 0.0, 0.0, 0.0])
    cmd = QUAD.rotor_speed_command(u)
    y, applied = QUAD.advance(x, u, 0.001, 10)
    expected = cmd + (x[13:] - cmd) * math.exp(-0.01 / RB.motor_time_constant)
    assert np.allclose(y[13:], expected, rtol=1e-13)
    # the applied input is the thrust of the rotors at the start: still hover
    assert applied[0] == pytest.approx(RB.mass * RB.gravity, rel=1e-12)


def test_rotor_limits_and_faults():
    x = IDEAL.hover_state()
    _, applied = IDEAL.advance(x, np.array([100.0, 0.0, 0.0, 0.0]), 0.001, 1)
    assert applied[0] == pytest.approx(4.0 * RB.max_rotor_thrust, rel=1e-12)
    assert np.all(IDEAL.rotor_speed_command(np.array([-5.0, 0, 0, 0])) == RB.rotor_speed_min)
    eff = np.array([1.0, 0.5, 1.0, 1.0])
    u = np.array([RB.mass * RB.gravity, 0.0, 0.0, 0.0])
    _, applied = IDEAL.advance(x, u, 0.001, 1, efficiency=eff)
    f = np.full(4, u[0] / 4) * eff
    assert np.allclose(applied, RB.input_mixer @ f, rtol=1e-12)


def test_period_contract_matches_the_paper_integrator_at_the_start():
    """Same u, limits, ceiling and efficiency: the same applied input as the paper plant's."""
    rng = np.random.default_rng(4)
    paper = paper_plant(PAPER)
    for _ in range(50):
        u = rng.normal(size=4) * np.array([8.0, 2.0, 2.0, 0.05]) + np.array([8.0, 0, 0, 0])
        eff = rng.uniform(0.5, 1.0, 4)
        ceiling = rng.uniform(0.5, 1.0) * PAPER.max_rotor_thrust  # a fault may lower it
        d_half = np.zeros((3, 6))
        applied_paper = integrators.advance(paper, np.zeros(12), np.zeros(4), u, d_half,
                                            0.001, 1, ceiling, eff)
        x, act = np.empty(LOOP_STATE_DIM), np.empty(4)
        integrators.reset(IDEAL.plant, x, act, np.zeros(12), np.full(4, 2.0))
        applied = integrators.advance(IDEAL.plant, x, act, u, d_half, 0.001, 1, ceiling, eff)
        assert np.allclose(applied, applied_paper, rtol=1e-12, atol=1e-12)


def test_quaternion_stays_unit():
    rng = np.random.default_rng(5)
    x = random_state(rng, RB, rate=3.0)
    for _ in range(200):  # 2 s of tumbling under random inputs
        x, _ = QUAD.advance(x, random_input(rng, RB), 0.001, 10)
        assert abs(np.linalg.norm(x[6:10]) - 1.0) < 1e-14


def test_rk4_is_fourth_order():
    rng = np.random.default_rng(6)
    x = random_state(rng, RB)
    u = random_input(rng, RB)
    ref, _ = QUAD.advance(x, u, 0.2 / 1600, 1600)
    errs = [np.max(np.abs(QUAD.advance(x, u, 0.2 / n, n)[0][:13] - ref[:13]))
            for n in (50, 100)]
    assert errs[0] / errs[1] > 12.0  # 16 for an exact fourth-order method


def test_nonfinite_state_is_reported():
    x = QUAD.hover_state()
    x[4] = np.nan
    with pytest.raises(FloatingPointError, match="vy"):
        QUAD.advance(x, np.array([8.0, 0, 0, 0]), 0.001, 2)


# ---------------------------------------------------------------------- conventions
def test_quaternion_and_euler_conventions_match_scipy():
    rng = np.random.default_rng(7)
    for _ in range(100):
        x12 = np.zeros(12)
        x12[3:6] = [rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)]
        x = paper_state_to_rigid(x12, np.zeros(4))
        r = Rotation.from_euler("ZYX", [x12[5], x12[4], x12[3]])  # R = Rz Ry Rx
        assert np.allclose(Rotation.from_quat(x[6:10]).as_matrix(), r.as_matrix(), atol=1e-14)


def test_paper_state_round_trip():
    rng = np.random.default_rng(8)
    for _ in range(200):
        x12 = rng.normal(size=12)
        x12[3] = rng.uniform(-3.0, 3.0)
        x12[4] = rng.uniform(-1.4, 1.4)
        x12[5] = rng.uniform(-20.0, 20.0)  # an unwrapped yaw survives via psi_near
        x = paper_state_to_rigid(x12, np.full(4, 600.0))
        back = rigid_state_to_paper(x, psi_near=x12[5] + 0.5)
        assert np.allclose(back, x12, rtol=1e-12, atol=1e-10)
    with pytest.raises(ValueError, match="state12"):
        paper_state_to_rigid(np.array([0, 0, 0, 0, math.pi / 2, 0, 0, 0, 0, 0, 0, 0.0]),
                             np.zeros(4))


def test_euler_rates_are_the_attitude_kinematics():
    """Euler rates from body rates equal the finite-difference rates of the attitude."""
    rng = np.random.default_rng(9)
    h = 1e-6
    for _ in range(50):
        e = np.array([rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)])
        w = rng.normal(size=3)
        r0 = Rotation.from_euler("ZYX", e[::-1])
        # body rates: R(t+h) = R(t) exp(h [w]x)
        rp = r0 * Rotation.from_rotvec(h * w)
        rm = r0 * Rotation.from_rotvec(-h * w)
        fd = (rp.as_euler("ZYX")[::-1] - rm.as_euler("ZYX")[::-1]) / (2 * h)
        out = np.empty(3)
        euler_rates(e[0], e[1], w[0], w[1], w[2], out)
        assert np.allclose(out, fd, atol=1e-6)
        back = np.empty(3)
        body_rates_of_euler(e[0], e[1], out, back)
        assert np.allclose(back, w, atol=1e-12)


def test_gyro_reads_body_rates():
    x = QUAD.hover_state()
    x[10:13] = [0.1, -0.2, 0.3]
    assert np.array_equal(body_rates(x), [0.1, -0.2, 0.3])
    assert body_rates(np.stack([x, x])).shape == (2, 3)


# ---------------------------------------------------------------------- the paper plant
def test_agrees_with_the_paper_plant_at_level_attitude():
    """Drag off, tau = 0, level, zero rates: identical accelerations for any input."""
    rng = np.random.default_rng(10)
    paper = Quadrotor(PAPER)
    for _ in range(100):
        x12 = np.zeros(12)
        x12[:3] = rng.normal(size=3)
        x12[5] = rng.uniform(-3, 3)
        x12[6:9] = rng.normal(size=3)
        u = np.array([rng.uniform(2, 15), rng.normal(), rng.normal(), 0.02 * rng.normal()])
        w = IDEAL.rotor_speed_command(u)
        if np.any(w <= RB.rotor_speed_min) or np.any(w >= RB.rotor_speed_max):
            continue  # outside the rotor range the paper model has no limit here
        xd = IDEAL.derivatives(paper_state_to_rigid(x12, w), w)
        pd = paper.derivatives(x12, u)
        assert np.allclose(xd[3:6], pd[6:9], rtol=1e-12, atol=1e-12)
        assert np.allclose(xd[10:13], pd[9:12], rtol=1e-12, atol=1e-12)


def test_agrees_with_the_paper_plant_for_small_rates():
    """From level hover under small moments the two plants differ at second order only."""
    paper_quad = Quadrotor(PAPER)

    def gap(eps: float) -> float:
        u = np.array([PAPER.weight, eps, -0.7 * eps, 0.05 * eps])
        x12 = np.zeros(12)
        x = IDEAL.hover_state()
        dt, n = 0.001, 300
        for _ in range(n):  # the paper plant by RK4 on its own derivative
            k1 = paper_quad.derivatives(x12, u)
            k2 = paper_quad.derivatives(x12 + 0.5 * dt * k1, u)
            k3 = paper_quad.derivatives(x12 + 0.5 * dt * k2, u)
            k4 = paper_quad.derivatives(x12 + dt * k3, u)
            x12 = x12 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x, _ = IDEAL.advance(x, u, dt, n)
        return float(np.max(np.abs(rigid_state_to_paper(x) - x12))), float(
            np.max(np.abs(x12[9:12])))

    (g1, rate1), (g2, _) = gap(0.02), gap(0.01)
    # attitudes reach ~3 mrad and rates ~17 mrad/s: the gap (angle x rate terms of the
    # Euler-rate kinematics) stays under 1 % of the largest rate
    assert g1 < 0.01 * rate1
    assert 3.0 < g1 / g2 < 5.0  # quadratic in the input size


# ---------------------------------------------------------------------- the closed loop's hooks
def test_loop_plant_functions():
    """``plant_reset``/``plant_period``/``plant_observe`` as the compiled loop calls them."""
    assert integrators.STATE_SIZES[type(QUAD.plant)] == (18, 4)
    bundle = integrators.plant_kernel(RB)
    assert isinstance(bundle, RigidBodyPlant)
    assert all(np.array_equal(a, b) for a, b in zip(bundle, QUAD.plant, strict=True))
    x12 = np.array([0.5, -1.0, 2.0, 0.05, -0.1, math.pi - 0.01, 1.0, 0, 0, 0.1, 0, 3.0])
    forces = np.array([1.5, 2.0, 2.5, 1.0])
    x, act = np.empty(LOOP_STATE_DIM), np.empty(4)
    integrators.reset(QUAD.plant, x, act, x12, forces)
    assert np.allclose(act, forces, rtol=1e-12)
    out = np.empty(12)
    integrators.observe(QUAD.plant, x, out)
    assert np.allclose(out, x12, atol=1e-12)
    u = np.array([8.0, 0.1, 0.0, 0.01])
    d_half = np.zeros((21, 6))
    ref, applied_ref = QUAD.advance(x[:17], u, 0.001, 10)
    applied = integrators.advance(QUAD.plant, x, act, u, d_half, 0.001, 10, math.inf,
                                  np.ones(4))
    assert np.array_equal(x[:17], ref) and np.array_equal(applied, applied_ref)
    assert np.allclose(act, RB.thrust_coefficient * x[13:17] ** 2)
    # the yaw turns past pi at 3 rad/s and stays continuous in what the loop observes
    for _ in range(10):
        integrators.advance(QUAD.plant, x, act, u, d_half, 0.001, 10, math.inf, np.ones(4))
    integrators.observe(QUAD.plant, x, out)
    assert out[5] > math.pi and out[5] == pytest.approx(rigid_state_to_paper(x[:17], 3.3)[5])


# ---------------------------------------------------------------------- RotorPy
@pytest.fixture(scope="module")
def rotorpy_vehicles() -> dict[str, RigidBodyParams]:
    pytest.importorskip("rotorpy.vehicles.multirotor")
    from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie
    from rotorpy.vehicles.hummingbird_params import quad_params as hummingbird

    return {"paper": dataclasses.replace(RB, gravity=ROTORPY_GRAVITY),
            "paper-x": dataclasses.replace(RigidBodyParams.from_quadrotor(
                PAPER, layout="x", motor_time_constant=0.03), gravity=ROTORPY_GRAVITY),
            "hummingbird": RigidBodyParams.from_rotorpy(hummingbird),
            "crazyflie": RigidBodyParams.from_rotorpy(crazyflie)}


def _rotorpy_state(x: np.ndarray) -> dict[str, np.ndarray]:
    return {"x": x[0:3].copy(), "v": x[3:6].copy(), "q": x[6:10].copy(),
            "w": x[10:13].copy(), "wind": np.zeros(3), "rotor_speeds": x[13:17].copy()}


@pytest.mark.parametrize("aero", [True, False])
@pytest.mark.parametrize("name", ["paper", "paper-x", "hummingbird", "crazyflie"])
def test_derivative_matches_rotorpy(rotorpy_vehicles, name, aero):
    from rotorpy.vehicles.multirotor import Multirotor

    p = rotorpy_vehicles[name]
    mine = RigidBodyQuadrotor(p if aero else p.without_aerodynamics())
    veh = Multirotor(p.to_rotorpy(), aero=aero)
    rng = np.random.default_rng(11)
    for _ in range(300):
        x = random_state(rng, p, speed=4.0, rate=2.0)
        # commands beyond both ends of the range exercise RotorPy's clipping
        cmd = rng.uniform(-0.2, 1.2, 4) * p.rotor_speed_max
        s = np.zeros(20)
        s[:13], s[16:] = x[:13], x[13:]
        ref = veh._s_dot_fn(0.0, s, np.clip(cmd, p.rotor_speed_min, p.rotor_speed_max))
        ref = np.concatenate([ref[:13], ref[16:]])
        got = mine.derivatives(x, cmd)
        assert np.allclose(got, ref, rtol=1e-10, atol=1e-10 * np.max(np.abs(ref)))
        # and RotorPy's public derivative of the accelerations
        pub = veh.statedot(_rotorpy_state(x), {"cmd_motor_speeds": cmd}, 0.01)
        assert np.allclose(got[3:6], pub["vdot"], rtol=1e-10, atol=1e-12)
        assert np.allclose(got[10:13], pub["wdot"], rtol=1e-10, atol=1e-10)
        # the paper input allocated to rotor speeds as RotorPy's cmd_ctbm allocates it
        u = random_input(rng, p) * rng.uniform(0.0, 3.0)
        l_arm = p.input_arm_length
        veh.control_abstraction = "cmd_ctbm"
        theirs = veh.get_cmd_motor_speeds(_rotorpy_state(x), {
            "cmd_thrust": u[0], "cmd_moment": np.array([l_arm * u[1], l_arm * u[2], u[3]])})
        veh.control_abstraction = "cmd_motor_speeds"
        assert np.allclose(mine.rotor_speed_command(u),
                           np.clip(theirs, p.rotor_speed_min, p.rotor_speed_max),
                           rtol=1e-12, atol=1e-9)


#: Agreement required over a short open-loop horizon at the closed loop's 1 ms step
#: (RotorPy integrating with DOP853 at 1e-13): position m, velocity m/s, quaternion,
#: body rates rad/s, rotor speeds rad/s.
HORIZON_TOL = {"position": 1e-6, "velocity": 1e-5, "quaternion": 1e-6, "rates": 1e-4,
               "rotors": 1e-5}
_GROUPS = {"position": slice(0, 3), "velocity": slice(3, 6), "quaternion": slice(6, 10),
           "rates": slice(10, 13), "rotors": slice(13, 17)}


@pytest.mark.parametrize(("name", "aero"), [("paper", True), ("paper", False),
                                            ("hummingbird", True), ("crazyflie", True)])
@pytest.mark.parametrize("horizon", [0.05, 0.1, 0.2])
def test_short_horizons_match_rotorpy(rotorpy_vehicles, name, aero, horizon):
    from rotorpy.vehicles.multirotor import Multirotor

    p = rotorpy_vehicles[name]
    mine = RigidBodyQuadrotor(p if aero else p.without_aerodynamics())
    veh = Multirotor(p.to_rotorpy(), aero=aero, control_abstraction="cmd_ctbm",
                     integrator_kwargs={"method": "DOP853", "rtol": 1e-13, "atol": 1e-13})
    rng = np.random.default_rng(12)
    dt, period = 0.001, 0.01
    for _ in range(4):
        x = random_state(rng, p, tilt=0.5)
        state = _rotorpy_state(x)
        for _ in range(int(round(horizon / period))):  # a new command every 10 ms
            u = random_input(rng, p)
            x, _ = mine.advance(x, u, dt, int(round(period / dt)))
            l_arm = p.input_arm_length
            state = veh.step(state, {"cmd_thrust": u[0], "cmd_moment": np.array(
                [l_arm * u[1], l_arm * u[2], u[3]])}, period)
        ref = np.concatenate([state["x"], state["v"], state["q"], state["w"],
                              state["rotor_speeds"]])
        for group, sl in _GROUPS.items():
            err = np.max(np.abs(x[sl] - ref[sl]))
            assert err < HORIZON_TOL[group], (group, err)
