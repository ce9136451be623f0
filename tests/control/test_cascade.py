"""The cascade tracks equally well at any reference yaw: the exact inversion of the force
equations turns the commanded acceleration into roll and pitch at the vehicle's heading."""

import math
from dataclasses import replace

import numpy as np
import pytest

from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.references.base import YawSpec
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
DURATION = 3.0


def _position_rmse(yaw: YawSpec, controller: str = "mpc") -> float:
    ref = Circle(radius=1.0, omega=math.pi / 2, altitude=1.0, yaw=yaw)
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(DURATION, 0.01, 10))
    res = run_trial(sc, make_controller(controller, ref, P, duration=DURATION))
    assert res.status.ok, res.status
    desired = ref.evaluate(res.times).position
    return float(np.sqrt(np.mean(np.sum((res.states[:, :3] - desired) ** 2, axis=1))))


@pytest.fixture(scope="module")
def level_rmse():
    rmse = {name: _position_rmse(YawSpec.constant(0.0), name) for name in ("mpc", "pid")}
    assert rmse["mpc"] < 0.02  # the circle at yaw 0 is tracked to centimetres
    return rmse


@pytest.mark.parametrize("controller", ["mpc", "pid"])
@pytest.mark.parametrize("yaw", [0.5, 1.0, -1.0, 2.5, -math.pi / 2])
def test_a_constant_reference_yaw_tracks_as_well_as_yaw_zero(level_rmse, controller, yaw):
    # a circle seen from a turned heading is the same problem: the same accuracy
    rmse = _position_rmse(YawSpec.constant(yaw), controller)
    assert rmse <= 1.25 * level_rmse[controller] + 1e-3, (rmse, level_rmse[controller])


@pytest.mark.parametrize("controller", ["mpc", "pid"])
def test_tangent_yaw_tracks_as_well_as_yaw_zero(level_rmse, controller):
    rmse = _position_rmse(YawSpec("tangent"), controller)
    assert rmse <= 1.5 * level_rmse[controller] + 2e-3, (rmse, level_rmse[controller])


@pytest.mark.parametrize("mode", ["rates", "attitude"])
def test_setpoints_for_an_autopilot_track_at_any_yaw(mode):
    from quadilc.sim.autopilot import AutopilotSettings

    def rmse(yaw):
        ref = Circle(radius=1.0, omega=math.pi / 2, altitude=1.0, yaw=YawSpec.constant(yaw))
        sc = Scenario(params=P, reference=ref, grid=TimeGrid(DURATION, 0.01, 10),
                      autopilot=AutopilotSettings(mode=mode))
        res = run_trial(sc, make_controller("mpc", ref, P, duration=DURATION, output=mode))
        assert res.status.ok, res.status
        desired = ref.evaluate(res.times).position
        return float(np.sqrt(np.mean(np.sum((res.states[:, :3] - desired) ** 2, axis=1))))

    level = rmse(0.0)
    assert level < 0.5  # it flies the circle (the inner loop's lag costs some accuracy)
    for yaw in (0.8, -2.0):
        assert rmse(yaw) <= 1.25 * level + 1e-3


@pytest.mark.parametrize("variant", ["mpc", "mpc-moments", "drag", "rates", "attitude"])
def test_the_steps_scratch_array_carries_nothing_from_one_step_to_the_next(variant):
    # the step's vectors live in the bundle's scratch (it allocates nothing): garbage left
    # there before a step must not change its command
    from dataclasses import replace

    from quadilc.control.controllers import FeedbackController
    from quadilc.disturbances import PaperDisturbance
    from quadilc.experiments.registry import FEEDBACK
    from quadilc.references import Lemniscate

    settings = FEEDBACK["mpc-moments" if variant == "mpc-moments" else "mpc"]
    if variant == "drag":
        settings = replace(settings, drag=(0.3, 0.3, 0.1))
    elif variant in ("rates", "attitude"):
        settings = replace(settings, output=variant)
    ref = Lemniscate()
    grid = TimeGrid(2.0, 0.01, 10)
    flown = run_trial(Scenario(P, ref, PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 3),
                               grid), FeedbackController(ref, P, settings, duration=2.0))
    clean, dirty = (FeedbackController(ref, P, settings, duration=2.0) for _ in range(2))
    assert clean.bundle.work is not dirty.bundle.work
    clean.begin_trial()
    dirty.begin_trial()
    for k, x in enumerate(flown.measurements):
        dirty.bundle.work[:] = np.nan
        np.testing.assert_array_equal(dirty.compute(k * 0.01, x), clean.compute(k * 0.01, x))


def _after_a_cut(ff_z: float) -> tuple[np.ndarray, int]:
    """The controller state after two steps at hover, rolled 0.3 rad, with a vertical
    feedforward ``ff_z`` (m/s²) on both, and the steps whose command was cut."""
    from quadilc.control.controllers import FeedbackController
    from quadilc.experiments.registry import FEEDBACK
    from quadilc.references import Hover

    fb = FeedbackController(Hover(), P, FEEDBACK["mpc"], duration=1.0)
    fb.begin_trial()
    x = np.zeros(12)
    x[2], x[3] = 1.0, 0.3
    ff = np.array([0.0, 0.0, ff_z])
    fb.compute_with_feedforward(0.0, x, ff)
    # the second measurement is off what the first step predicted (a disturbance acted)
    x2 = x.copy()
    x2[6:9] = (0.05, -0.05, 0.1)
    x2[9] = 0.5
    fb.compute_with_feedforward(0.01, x2, ff)
    return fb.state.copy(), fb.diagnostics.saturated_steps


def test_the_step_is_continuous_in_the_feedforward_where_the_rotors_start_to_cut():
    # a thrust near the rotors' ceiling leaves the roll command less room: somewhere between
    # these feedforwards the first command starts to be cut. What the controller does next
    # must not jump there (a hold of every estimate from the first cut on made the closed
    # loop, and the learning's rehearsed steps, jump with a feedforward change of µm/s²)
    lo, hi = 0.0, 15.0
    assert _after_a_cut(lo)[1] == 0 and _after_a_cut(hi)[1] > 0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _after_a_cut(mid)[1] == 0 else (lo, mid)
    below, above = _after_a_cut(lo)[0], _after_a_cut(hi)[0]
    assert hi - lo < 1e-9
    # across the onset the state moves by what a 1e-9 m/s² change explains, not by an
    # estimator correction (of order 0.01-0.1 at this measurement)
    assert np.abs(above - below).max() <= 1e-6, np.abs(above - below).max()


@pytest.mark.parametrize("yaw_error", [0.6, -1.2])
def test_a_yaw_error_turns_no_thrust_away_from_the_commanded_acceleration(yaw_error):
    # the roll and pitch loops act about the heading the vehicle has, so the commanded
    # angles must be inverted there: then the thrust points where the position loop asks
    # whatever the yaw (a yaw the allocation could not hold, its authority being a small
    # fraction of roll/pitch's), not turned by the yaw error into the other axis
    from quadilc.control.controllers import FeedbackController
    from quadilc.experiments.registry import FEEDBACK
    from quadilc.plant.rotations import rotation_zyx
    from quadilc.references import Hover

    fb = FeedbackController(Hover(), P, replace(FEEDBACK["mpc"], output="attitude"),
                            duration=1.0)
    fb.begin_trial()
    x = np.zeros(12)
    x[0], x[2], x[5] = 0.5, 1.0, yaw_error  # 0.5 m east of the hover point, turned
    u = fb.compute(0.0, x)
    r = np.empty((3, 3))
    rotation_zyx(u[1], u[2], yaw_error, r)
    thrust_dir = r[:, 2]
    # the position loop asks for a push back west (−x) only: the thrust's north part
    # stays within 1 % of its west part (inverted at the reference's yaw it is tan(yaw
    # error) of it: 68 % and 257 % here)
    assert thrust_dir[0] < 0.0
    assert abs(thrust_dir[1]) <= 0.01 * abs(thrust_dir[0]), thrust_dir
