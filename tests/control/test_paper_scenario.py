"""The paper's literal scenario: bandwidths and guards that follow the actuators (issue 14).

One code path serves bounded and unbounded vehicles: the bandwidth scale is 1 for a vehicle
with the paper preset's rotor limits (so its figures do not move) and reaches the control
rate's bound without limits; the tilt guard and the braking guard are inactive wherever the
command stays away from them.
"""

import math

import numpy as np
import pytest

from quadilc.control.bandwidth import (
    NOMINAL_ATTITUDE_BANDWIDTH,
    RATE_FRACTION,
    attitude_authority,
    bandwidth_scale,
    scaled_law,
)
from quadilc.control.cascade import braking_guard, guarded_vertical_force
from quadilc.control.loop_laws import PIDGains, SMCGains
from quadilc.control.mpc import MPCSettings
from quadilc.experiments.registry import FEEDBACK
from quadilc.plant.params import QuadrotorParams

DT = 0.01


@pytest.mark.parametrize("ratio", [2.0, 2.5, 3.0])
def test_bounded_paper_vehicles_keep_the_nominal_loops(ratio):
    model = QuadrotorParams.paper(ratio)
    assert bandwidth_scale(model, DT, 0.8) == 1.0
    settings = FEEDBACK["mpc"]
    pos, att = settings.loop_laws(model, DT)
    assert pos is settings.position and att is settings.attitude
    assert settings.command_scale(model, DT) == 1.0


def test_unbounded_actuators_give_loops_at_the_control_rates_bound():
    model = QuadrotorParams.paper_literal()
    assert attitude_authority(model) == math.inf
    s = bandwidth_scale(model, DT, 0.8)
    top = RATE_FRACTION / DT / NOMINAL_ATTITUDE_BANDWIDTH
    assert top / 2 < s <= top  # in whole octaves
    # a faster control rate allows faster loops
    assert bandwidth_scale(model, DT / 2, 0.8) == pytest.approx(2 * s)


@pytest.mark.parametrize("mass_scale", [0.8, 1.2, 1.5])
def test_a_model_error_of_tens_of_percent_does_not_retune_the_loops(mass_scale):
    model = QuadrotorParams.paper().scaled(mass=mass_scale)
    assert bandwidth_scale(model, DT, 0.8) == 1.0


def test_a_stronger_bounded_vehicle_gets_faster_loops_than_a_weaker_one():
    weak = QuadrotorParams.paper(2.5)
    strong = QuadrotorParams(min_rotor_thrust=0.0, max_rotor_thrust=20.0, Ix=0.004,
                             Iy=0.004, Iz=0.008)  # 10x the authority
    assert bandwidth_scale(strong, DT, 0.8) > bandwidth_scale(weak, DT, 0.8)


def test_scaled_laws_run_as_if_time_ran_faster():
    s = 3.0
    pid = scaled_law(PIDGains(kp=2.0, kd=1.0, ki=0.5), s, DT)
    assert (pid.kp, pid.kd, pid.ki) == pytest.approx((18.0, 3.0, 13.5))
    smc = scaled_law(SMCGains(lam=1.5, gain=1.0, boundary=0.2, linear=1.5), s, DT)
    assert (smc.lam, smc.gain, smc.linear, smc.boundary) == pytest.approx((4.5, 9.0, 4.5, 0.6))
    mpc = scaled_law(MPCSettings(period=0.09, r=0.1, q_rate=0.01, correction_gain=0.02), s, DT)
    assert mpc.period == pytest.approx(0.03)
    assert mpc.r == pytest.approx(0.1 / s ** 4)
    assert mpc.q_rate == pytest.approx(0.01 / s ** 2)
    assert mpc.correction_gain == pytest.approx(0.06)


def test_tilt_guard_is_inactive_away_from_it_and_never_passed():
    weight = 7.84
    cot = 1.0 / math.tan(math.radians(86.0))
    # far from the guard: the same bits
    for fz, fh in [(7.84, 0.0), (20.0, 5.0), (1.0, 3.0)]:
        assert guarded_vertical_force(fz, fh, cot, weight) == fz
    fh = 14.0
    fz = np.linspace(-30.0, 5.0, 2001)
    held = np.array([guarded_vertical_force(v, fh, cot, weight) for v in fz])
    tilt = np.degrees(np.arctan2(fh, held))
    assert tilt.max() <= 86.0 + 1e-9
    # a smooth maximum: monotone and without jumps
    steps = np.diff(held)
    assert np.all(steps >= -1e-12)
    assert np.max(steps) <= np.max(np.diff(fz)) + 1e-12


def test_braking_guard_acts_only_when_the_predicted_angle_passes_it():
    gains = (2500.0, 0.032)
    limit = math.radians(88.0)
    assert braking_guard(3.0, 0.5, 1.0, limit, gains) == 3.0
    # heading past the limit: decelerates, whatever the law asked
    assert braking_guard(3.0, 1.4, 10.0, limit, gains) < -100.0
    assert braking_guard(-3.0, -1.4, -10.0, limit, gains) > 100.0


def test_a_disturbance_estimate_makes_pd_loops_offset_free():
    from dataclasses import replace

    from quadilc.control.controllers import FeedbackController
    from quadilc.disturbances import Constant
    from quadilc.references import Hover
    from quadilc.sim.grid import TimeGrid
    from quadilc.sim.runner import Scenario, run_trial

    model = QuadrotorParams.paper()
    ref = Hover(point=(0, 0, 1))
    # a torque disturbance too: the attitude PD has no integral action of its own
    dist = Constant(value=(0.5, -0.4, 1.0, 0.01, -0.01, 0.0))
    sc = Scenario(params=model, reference=ref, disturbance=dist, grid=TimeGrid(20.0, 0.01, 10))
    pos = PIDGains(kp=2.5, kd=1.6, correction_gain=0.02)
    base = replace(FEEDBACK["pid"], position=pos,
                   attitude=PIDGains(kp=36.0, kd=8.3, correction_gain=0.05))
    res = run_trial(sc, FeedbackController(ref, model, base))
    assert res.status.ok
    assert np.abs(res.position_error[-100:]).max() < 1e-3
    # without the estimates the same loops keep an offset
    off = replace(base, position=replace(pos, correction_gain=0.0),
                  attitude=PIDGains(kp=36.0, kd=8.3))
    res0 = run_trial(sc, FeedbackController(ref, model, off))
    assert np.abs(res0.position_error[-100:]).max() > 1e-2


def test_pid_with_a_disturbance_estimate_has_no_integral_of_its_own():
    with pytest.raises(ValueError, match="ki"):
        PIDGains(kp=1.0, kd=1.0, ki=0.5, correction_gain=0.02)


def test_attitude_limits_at_the_hover_thrust_are_the_fixed_ones_and_grow_above_it():
    # and never narrower than the fixed ones (where the rotors' margin is smaller, the
    # allocation's priority keeps them in range, as with the fixed limits)
    from dataclasses import replace

    from quadilc.control.cascade import attitude_limits_at
    from quadilc.control.controllers import FeedbackController, command_limits
    from quadilc.references import Hover

    model = QuadrotorParams.paper()
    settings = replace(FEEDBACK["mpc"], dynamic_authority=True)
    ctl = FeedbackController(Hover(point=(0, 0, 1)), model, settings, duration=1.0)
    _, fixed = command_limits(model, settings)
    np.testing.assert_allclose(attitude_limits_at(ctl.bundle, model.weight), fixed)
    above = attitude_limits_at(ctl.bundle, 1.4 * model.weight)
    assert np.all(np.abs(above) > np.abs(fixed))
    for thrust in (0.6 * model.weight, 4 * model.max_rotor_thrust):
        np.testing.assert_allclose(attitude_limits_at(ctl.bundle, thrust), fixed)


def test_moment_feedforward_reaches_the_moments_after_the_attitude_loop():
    from dataclasses import replace

    from quadilc.control.controllers import FeedbackController
    from quadilc.references import Hover

    model = QuadrotorParams.paper()
    ref = Hover(point=(0, 0, 1))
    plain = FeedbackController(ref, model, FEEDBACK["mpc"], duration=1.0)
    six = FeedbackController(ref, model, replace(FEEDBACK["mpc"], moment_feedforward=True),
                             duration=1.0)
    assert plain.feedforward_size == 3 and six.feedforward_size == 6
    state = np.zeros(12)
    state[2] = 1.0
    for c in (plain, six):
        c.begin_trial()
    u0 = plain.compute_with_feedforward(0.0, state, np.zeros(3))
    ff = np.array([0.0, 0.0, 0.0, 2.0, -1.0, 0.0])  # rad/s² on roll and pitch
    u1 = six.compute_with_feedforward(0.0, state, ff)
    assert u1[0] == pytest.approx(u0[0])
    assert u1[1] - u0[1] == pytest.approx(model.Ix * 2.0 / model.arm_length)
    assert u1[2] - u0[2] == pytest.approx(-model.Iy * 1.0 / model.arm_length)
    with pytest.raises(ValueError, match="moment_feedforward"):
        replace(FEEDBACK["mpc"], moment_feedforward=True, output="rates")


@pytest.mark.parametrize("vehicle", [QuadrotorParams.paper(), QuadrotorParams.paper_literal()],
                         ids=["paper", "literal"])
@pytest.mark.parametrize("name", ["smc", "pid", "mpc"])
def test_the_cascades_are_stable_at_hover_on_bounded_and_unbounded_vehicles(name, vehicle):
    # the sliding mode's boundary-layer loop once sat on the attitude loop's bandwidth
    # (spectral radius 1.004 at hover, 2.5 without rotor limits)
    from quadilc.analysis.loops import LoopSettings, linear_loop
    from quadilc.experiments.registry import make_controller
    from quadilc.references import Lemniscate

    ctl = make_controller(name, Lemniscate(), vehicle)
    loop, _ = linear_loop(ctl, vehicle, 10, LoopSettings())
    assert loop.closed_loop().pruned(unreachable=False).spectral_radius() < 1.0
