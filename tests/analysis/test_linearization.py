"""The linear models at hover against the nonlinear closed loop they stand for.

- A small set-point step flown with ``run_trial`` (the compiled nonlinear loop, RK4 plant)
  minus the same hover flown without it is the linear closed loop's response to the
  reference offset, up to a remainder of second order in the step: within 1 % of the step
  at 1 cm, and shrinking at least 3x when the step shrinks 4x (a second-order remainder
  shrinks 4x; z is exactly linear at zero tilt, so only its size is checked).
- On the real loops, each channel's gain and delay margins do what they promise: the loop
  closed with that channel's gain scaled by its gain margin, or delayed by whole periods
  either side of its delay margin, crosses from stable to unstable (closed-loop eigenvalues,
  independent of the frequency-domain search).
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadilc.analysis.loops import (
    CHANNELS,
    LinearLoop,
    LoopSettings,
    analyze_loops,
    linear_loop,
    loop_margins,
    setpoint_controller,
)
from quadilc.control.controllers import FeedbackController
from quadilc.experiments.registry import FEEDBACK, make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover, Step
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

VEHICLE = QuadrotorParams.paper()
T = 0.01
N = 300  # 3 s: the step at 0.5 s and most of its transient
HOVER = (0.0, 0.0, 1.0)


def _flight(name: str, reference, steps: int = N) -> np.ndarray:
    d = steps * T
    ctl = setpoint_controller(make_controller(name, reference, VEHICLE, T, d), reference, d)
    res = run_trial(Scenario(params=VEHICLE, reference=reference, grid=TimeGrid(d, T, 10)),
                    ctl)
    assert res.status.ok
    return res.states[:, :3]


@pytest.fixture(scope="module")
def loops() -> dict[str, LinearLoop]:
    out = {}
    for name in FEEDBACK:
        ctl = make_controller(name, Hover(point=HOVER), VEHICLE, T, 20.0)
        out[name], _ = linear_loop(ctl, VEHICLE, 10, LoopSettings(hover=HOVER))
    return out


@pytest.mark.parametrize("name", sorted(FEEDBACK))
@pytest.mark.parametrize("axis", [0, 2])
def test_a_small_step_flown_matches_the_linear_model(loops, name, axis):
    hover = _flight(name, Hover(point=HOVER))
    closed = loops[name].closed_loop()
    errors = []
    for size in (1e-2, 2.5e-3):
        p1 = list(HOVER)
        p1[axis] += size
        step = Step(p0=HOVER, p1=tuple(p1), t_step=0.5, duration=T)
        flown = _flight(name, step) - hover
        # the linear model's input: the reference offset the controller reads each period
        offset = step.evaluate(np.arange(N + 1) * T).position - np.array(HOVER)
        u = np.zeros((N + 1, closed.b.shape[1]))
        u[:, :3] = offset
        predicted = closed.simulate(u)[:, :3]
        assert np.max(np.abs(flown[:, axis])) > 0.5 * size  # the step was flown
        errors.append(float(np.max(np.abs(flown - predicted))) / size)
    assert errors[0] < 0.01, errors
    if axis == 0:
        assert errors[1] < errors[0] / 3.0, errors


@pytest.fixture(scope="module")
def mismatched() -> dict[str, tuple[LinearLoop, object]]:
    # the controllers' model 20 % heavier and 20 % less inert than the vehicle, rotors lagging
    vehicle = replace(VEHICLE, motor_time_constant=0.03)
    model = vehicle.scaled(mass=1.2, inertia=0.8)
    out = {}
    for name in ("pid", "mpc"):
        ctl = make_controller(name, Hover(point=HOVER), model, T, 20.0)
        out[name] = linear_loop(ctl, vehicle, 10, LoopSettings(hover=HOVER))
    return out


@pytest.mark.parametrize("name", ["pid", "mpc"])
def test_under_a_model_error_the_hover_is_the_vehicles_equilibrium(mismatched, name):
    # integrators and estimates settle where the true weight is held
    _, point = mismatched[name]
    assert point.residual < 1e-9
    assert point.plant.input[0] == pytest.approx(VEHICLE.weight, rel=1e-9)
    assert np.allclose(point.plant.input[1:], 0.0, atol=1e-12)


@pytest.mark.parametrize("name", ["pid", "mpc", "se3", "mpc mismatched"])
def test_each_channels_margins_put_the_real_loop_on_the_edge(loops, mismatched, name):
    loop = mismatched["mpc"][0] if name == "mpc mismatched" else loops[name]
    assert loop.closed_loop().pruned(unreachable=False).spectral_radius() < 1.0
    if name == "mpc mismatched":  # a conditionally stable roll loop: three crossovers
        roll = loop_margins(loop.broken_at_input(1).pruned())
        assert len(roll.crossovers) == 3 and roll.gain_margin_low is not None
    for i, channel in enumerate(CHANNELS):
        broken = loop.broken_at_input(i).pruned()
        m = loop_margins(broken)
        if m.gain_margin is not None:
            g = 10 ** (m.gain_margin / 20)
            assert _radius(broken, g * (1 - 1e-4)) < 1.0, channel
            assert _radius(broken, g * (1 + 1e-4)) > 1.0, channel
        if m.gain_margin_low is not None:  # a gain reduced below it destabilizes too
            g = 10 ** (m.gain_margin_low / 20)
            assert _radius(broken, g * (1 + 1e-4)) < 1.0, channel
            assert _radius(broken, g * (1 - 1e-4)) > 1.0, channel
        d = m.delay_margin_periods
        assert d is not None and abs(d - round(d)) > 1e-2, channel
        assert _radius(broken, 1.0, math.floor(d)) < 1.0, channel
        assert _radius(broken, 1.0, math.ceil(d)) > 1.0, channel


def _radius(loop, gain: float = 1.0, delay: int = 0) -> float:
    """Spectral radius of the broken loop closed as v = −gain · z^{-delay} · L v."""
    n = loop.states
    size = n + delay
    a = np.zeros((size, size))
    a[:n, :n] = loop.a
    if delay == 0:
        a[:n, :n] -= gain * loop.b @ loop.c
    else:
        a[n, :n] = -gain * loop.c[0]
        for i in range(1, delay):
            a[n + i, n + i - 1] = 1.0
        a[:n, size - 1] = loop.b[:, 0]
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def test_the_sliding_mode_hover_is_found_stable_and_is(loops):
    # the linear model says the SMC cascade's hover is stable (its sliding poles sit below
    # the attitude loop, docs/paper-scenario.md); flown, a 1 mm set-point step settles
    # (before that tuning the model said unstable and the flown step grew to a limit cycle)
    assert loops["smc"].closed_loop().pruned(unreachable=False).spectral_radius() < 1.0
    step = Step(p0=HOVER, p1=(1e-3, 0.0, 1.0), t_step=0.5, duration=T)
    err = np.abs(_flight("smc", step, 800)[:, 0] - 1e-3)
    assert np.max(err[-100:]) < 0.2 * 1e-3  # within a fifth of the step, 7 s after it


def test_a_multirate_loop_is_refused():
    settings = replace(FEEDBACK["pid"], position_period=0.02)
    ctl = FeedbackController(Hover(point=HOVER), VEHICLE, settings, T, "pid-20ms", 20.0)
    with pytest.raises(ValueError, match="not time-invariant"):
        analyze_loops(ctl, VEHICLE)
