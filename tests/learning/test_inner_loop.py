"""The attitude inner loop identified in body axes (learning/inner_loop.py)."""

import numpy as np
import pytest

from quadilc.control.cascade import OUTPUT_ATTITUDE
from quadilc.learning.inner_loop import (
    InnerLoopModel,
    attitude_errors,
    body_rates_of,
    identify,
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


def test_the_model_plant_flies_the_identified_body_frame_loop():
    # one short period of the model plant against the same law stepped by hand
    p = QuadrotorParams.paper()
    model = InnerLoopModel(paper_plant(p), OUTPUT_ATTITUDE, A_TRUE, C_TRUE)
    x = np.zeros(12)
    x[3:6] = [0.45, -0.2, 0.3]
    x[9:12] = [0.3, -1.2, 0.4]
    u = np.array([p.mass * p.gravity, 0.2, 0.1, 0.25])
    dt = 1e-6
    xs = x.copy()
    advance(model, xs, np.zeros(4), u, np.zeros((3, 6)), dt, 1, p.max_rotor_thrust,
            np.ones(4))
    w0, w1 = body_rates_of(np.stack([x, xs]))
    e = attitude_errors(x[None, 3:6], u[None, 1:4])[0]
    np.testing.assert_allclose((w1 - w0) / dt, -A_TRUE * e - C_TRUE * w0, rtol=1e-3,
                               atol=1e-3)


@pytest.mark.parametrize("bad", [np.nan])
def test_nonfinite_samples_are_left_out(bad):
    states, commands = _flight(n=1000)
    states[100, 4] = bad
    a, c = identify(states, commands, OUTPUT_ATTITUDE, 0.01)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(c))
