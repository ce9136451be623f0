"""The attitude inner loop identified in body axes (learning/inner_loop.py)."""

import numpy as np
import pytest

from quadilc.control.cascade import OUTPUT_ATTITUDE
from quadilc.learning.inner_loop import (
    InnerLoopModel,
    applied_through_rotors,
    attitude_errors,
    body_rates_of,
    identify,
    identify_model,
)
from quadilc.plant.dynamics import paper_plant
from quadilc.plant.integrators import advance
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rotations import euler_rates, rotations_zyx

A_TRUE, C_TRUE = np.array([300.0, 250.0, 20.0]), np.array([55.0, 45.0, 9.0])


def _euler_rates(angles, w):
    out = np.empty(3)
    euler_rates(angles[0], angles[1], w[0], w[1], w[2], out)
    return out


def _flight(n=3000, t=0.01, sub=20):
    """A synthetic vehicle behind an SO(3) attitude PD (``ω̇ = −a e_R − c ω``, RotorPy's
    cmd_ctatt) tracking random-walk setpoints that tilt up to ~0.5 rad; 12-states (n, 12)
    and commands (n, 4), sampled every ``t`` s."""
    rng = np.random.default_rng(1)
    sp = np.clip(np.cumsum(rng.normal(scale=0.02, size=(n, 3)), axis=0), -0.5, 0.5)
    states, commands = np.zeros((n, 12)), np.zeros((n, 4))
    ang, w = np.zeros(3), np.zeros(3)
    h = t / sub
    for k in range(n):
        states[k, 3:6], states[k, 9:12] = ang, _euler_rates(ang, w)
        commands[k, 1:] = sp[k]
        for _ in range(sub):
            e = attitude_errors(ang[None], sp[k][None])[0]
            w = w + h * (-A_TRUE * e - C_TRUE * w)
            ang = ang + h * _euler_rates(ang, w)
    return states, commands


def test_the_attitude_errors_are_the_body_rotation_past_the_setpoint():
    # a small rotation δ about body axis i past the setpoint reads δ on axis i
    sp = np.array([[0.4, -0.3, 1.0]])
    r = rotations_zyx(sp)[0]
    for i in range(3):
        delta = np.zeros(3)
        delta[i] = 1e-4
        rx = np.array([[0, -delta[2], delta[1]], [delta[2], 0, -delta[0]],
                       [-delta[1], delta[0], 0]])
        rot = r @ (np.eye(3) + rx)
        # the Z-Y-X angles of the rotated attitude
        ang = np.array([np.arctan2(rot[2, 1], rot[2, 2]), -np.arcsin(rot[2, 0]),
                        np.arctan2(rot[1, 0], rot[0, 0])])
        np.testing.assert_allclose(attitude_errors(ang[None], sp)[0], delta, atol=1e-8)


def test_the_body_frame_loop_is_identified_at_a_tilt():
    states, commands = _flight()
    a, c = identify(states, commands, OUTPUT_ATTITUDE, 0.01)
    # the fit sees the loop only at the 100 Hz samples: within 10 % of its gains
    np.testing.assert_allclose(a, A_TRUE, rtol=0.1)
    np.testing.assert_allclose(c, C_TRUE, rtol=0.1)


def _one_step(model, x, u, p, dt=1e-6):
    """One RK4 step of ``dt`` s of the model plant from ``x`` under ``u``: the state after
    it, the body rates before, their rate of change over it and the attitude error."""
    xs = x.copy()
    advance(model, xs, np.zeros(4), u, np.zeros((3, 6)), dt, 1, p.max_rotor_thrust,
            np.ones(4))
    w0, w1 = body_rates_of(np.stack([x, xs]))
    return xs, w0, (w1 - w0) / dt, attitude_errors(x[None, 3:6], u[None, 1:4])[0]


def test_the_model_plant_flies_the_identified_body_frame_loop():
    # one short period of the model plant against the same law stepped by hand
    p = QuadrotorParams.paper()
    model = InnerLoopModel(paper_plant(p), OUTPUT_ATTITUDE, A_TRUE, C_TRUE,
                           rotor_limits=False)
    x = np.zeros(12)
    x[3:6] = [0.45, -0.2, 0.3]
    x[9:12] = [0.3, -1.2, 0.4]
    u = np.array([p.mass * p.gravity, 0.2, 0.1, 0.25])
    _, w0, wd, e = _one_step(model, x, u, p)
    np.testing.assert_allclose(wd, -A_TRUE * e - C_TRUE * w0, rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("bad", [np.nan])
def test_nonfinite_samples_are_left_out(bad):
    states, commands = _flight(n=1000)
    states[100, 4] = bad
    a, c = identify(states, commands, OUTPUT_ATTITUDE, 0.01)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(c))


PAPER = paper_plant(QuadrotorParams.paper(2.5))


def _clipped_flight(n=2000, t=0.01, sub=10):
    """The synthetic SO(3) attitude PD of :func:`_flight`, at RotorPy's gains, on the paper
    vehicle, whose rotors clip it (0 .. 4.9 N each, I_x = 0.042 kg m²: about 11 rad/s² of
    roll authority at hover) whenever the attitude is a few degrees off: setpoints that
    step every 0.3 s by up to ±0.3 rad, the thrust near hover."""
    rng = np.random.default_rng(2)
    hold = int(0.3 / t)
    sp = np.repeat(rng.uniform(-0.3, 0.3, size=(n // hold + 1, 3)), hold, axis=0)[:n]
    thrust = 0.8 * 9.8 * (1.0 + 0.2 * np.sin(np.arange(n) * t))
    states, commands = np.zeros((n, 12)), np.zeros((n, 4))
    ang, w = np.zeros(3), np.zeros(3)
    h = t / sub
    for k in range(n):
        states[k, 3:6], states[k, 9:12] = ang, _euler_rates(ang, w)
        commands[k] = [thrust[k], *sp[k]]
        for _ in range(sub):
            e = attitude_errors(ang[None], sp[k][None])[0]
            demand = -A_RPY * e - C_RPY * w
            w = w + h * applied_through_rotors(PAPER, thrust[k:k + 1], demand[None], w[None])[0]
            ang = ang + h * _euler_rates(ang, w)
    return states, commands


A_RPY, C_RPY = np.array([310.0, 310.0, 20.0]), np.array([57.0, 57.0, 8.9])


def test_a_loop_the_rotors_clip_is_identified_through_their_limits():
    states, commands = _clipped_flight()
    # the rotors clip the loop on a good share of the samples
    w = body_rates_of(states)
    e = attitude_errors(states[:, 3:6], commands[:, 1:4])
    demand = -A_RPY * e - C_RPY * w
    given = applied_through_rotors(PAPER, commands[:, 0], demand, w)
    assert np.mean(np.any(np.abs(given - demand) > 1e-6, axis=1)) > 0.05
    model = identify_model(states, commands, OUTPUT_ATTITUDE, 0.01, PAPER)
    assert model.rotor_limits
    np.testing.assert_allclose(model.angle_gain, A_RPY, rtol=0.1)
    np.testing.assert_allclose(model.rate_gain, C_RPY, rtol=0.1)
    # fitted without the limits, the shortfall reads as a softer roll/pitch loop
    a0, _ = identify(states, commands, OUTPUT_ATTITUDE, 0.01)
    assert np.all(a0[:2] < 0.9 * A_RPY[:2]), a0


def test_the_model_plant_flies_the_loop_through_the_rotors():
    # a demand beyond the rotors: the model plant's angular acceleration and thrust are
    # the clipped rotors', not the law's
    p = QuadrotorParams.paper(2.5)
    model = InnerLoopModel(PAPER, OUTPUT_ATTITUDE, A_RPY, C_RPY, rotor_limits=True)
    x = np.zeros(12)
    x[3:6] = [0.3, -0.1, 0.2]
    x[9:12] = [0.5, -0.4, 0.1]
    u = np.array([0.6 * p.mass * p.gravity, 0.0, 0.1, 0.25])
    dt = 1e-6
    xs, w0, wd, e = _one_step(model, x, u, p, dt)
    demand = -A_RPY * e - C_RPY * w0
    given = applied_through_rotors(PAPER, u[:1], demand[None], w0[None])[0]
    assert np.max(np.abs(given - demand)) > 10.0  # the case is a clipped one
    np.testing.assert_allclose(wd, given, rtol=1e-3, atol=1e-3)
    # the vertical acceleration is the clipped rotors' thrust, not the commanded one
    r = rotations_zyx(x[None, 3:6])[0]
    q = 0.25 * u[0]
    m = demand * np.array([p.Ix, p.Iy, p.Iz]) + np.cross(w0, w0 * np.array([p.Ix, p.Iy, p.Iz]))
    f = np.clip([q - 0.5 * m[1] / p.arm_length - m[2] / (4 * p.yaw_moment_coefficient),
                 q - 0.5 * m[0] / p.arm_length + m[2] / (4 * p.yaw_moment_coefficient),
                 q + 0.5 * m[1] / p.arm_length - m[2] / (4 * p.yaw_moment_coefficient),
                 q + 0.5 * m[0] / p.arm_length + m[2] / (4 * p.yaw_moment_coefficient)],
                0.0, p.max_rotor_thrust)
    assert abs(sum(f) - u[0]) > 0.5
    np.testing.assert_allclose((xs[8] - x[8]) / dt, r[2, 2] * sum(f) / p.mass - p.gravity,
                               rtol=1e-3)


def test_a_loop_the_rotors_do_not_clip_keeps_the_unclipped_fit():
    # the synthetic loop of _flight is not clipped (its vehicle has the authority): fitted
    # through the paper vehicle's rotor limits it would be explained worse, so the
    # unclipped model is kept, with the gains identify finds
    states, commands = _flight()
    commands[:, 0] = 0.8 * 9.8
    model = identify_model(states, commands, OUTPUT_ATTITUDE, 0.01, PAPER)
    assert not model.rotor_limits
    a, c = identify(states, commands, OUTPUT_ATTITUDE, 0.01)
    np.testing.assert_array_equal(model.angle_gain, a)
    np.testing.assert_array_equal(model.rate_gain, c)


def _lagged_flight(lag, n=1500, t=0.01):
    """The rotor-limited loop at RotorPy's gains with rotors that follow their command with
    a first-order ``lag`` (s), flown by the model's own lagged kernel from random
    setpoint steps; 12-states (n, 12) and commands (n, 4)."""
    from quadilc.learning.inner_loop import _held, _rk4

    truth = InnerLoopModel(PAPER, OUTPUT_ATTITUDE, A_RPY, C_RPY, rotor_limits=True,
                           rotor_lag=lag)
    rng = np.random.default_rng(3)
    hold = int(0.3 / t)
    sp = np.repeat(rng.uniform(-0.3, 0.3, size=(n // hold + 1, 3)), hold, axis=0)[:n]
    x = np.zeros(16)
    x[8] = 0.0
    x[12:] = 0.25 * 0.8 * 9.8
    states, commands = np.zeros((n, 12)), np.zeros((n, 4))
    for k in range(n):
        states[k] = x[:12]
        commands[k] = [0.8 * 9.8 * (1.0 + 0.2 * np.sin(k * t)), *sp[k]]
        _rk4(truth, x, _held(truth, commands[k], PAPER.max_rotor_thrust),
             PAPER.max_rotor_thrust, t / 10, 10, True)
    return states, commands


@pytest.mark.parametrize("lag", [0.03, 0.06])
def test_the_rotor_lag_is_identified_with_the_loop(lag):
    states, commands = _lagged_flight(lag)
    model = identify_model(states, commands, OUTPUT_ATTITUDE, 0.01, PAPER)
    assert model.rotor_limits
    assert model.rotor_lag == pytest.approx(lag, rel=0.1)
    np.testing.assert_allclose(model.angle_gain, A_RPY, rtol=0.1)
    np.testing.assert_allclose(model.rate_gain, C_RPY, rtol=0.1)


def test_no_lag_is_identified_where_the_rotors_follow_at_once():
    states, commands = _clipped_flight()
    model = identify_model(states, commands, OUTPUT_ATTITUDE, 0.01, PAPER)
    # the rotors of _clipped_flight follow at once: what is fitted is at most the
    # resolution of the model's integration (a few ms), not a lag of the loop
    assert model.rotor_lag < 0.005


@pytest.mark.slow
def test_mpc_ilc_through_rotorpy_cmd_ctatt_meets_the_target():
    """configs/rotorpy-ctatt.toml as shipped: RotorPy 3.0.0's attitude PD (310 1/s², 57 1/s
    roll and pitch), per-rotor clipping, 30 ms rotor lag; a few minutes of wall time."""
    pytest.importorskip("rotorpy.vehicles.multirotor")
    from quadilc.experiments.config import parse_config, read_toml
    from quadilc.sim.runner import run_trial

    cfg = parse_config(read_toml("configs/rotorpy-ctatt.toml"), "rotorpy-ctatt")
    ctl = cfg.controller("mpc-ilc")
    r3 = np.array([run_trial(cfg.scenario, ctl, trial=j).rmse_3d() for j in range(5)])
    # issue 15, item 1: falls every trial (no rollback), <= 10 mm 3-D at trial 5
    assert not any(e.rolled_back for e in ctl.events), r3
    assert np.all(r3[1:] < r3[:-1]), r3
    assert r3[4] <= 0.010, r3
