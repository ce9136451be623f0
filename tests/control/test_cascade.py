"""The cascade tracks equally well at any reference yaw: the exact inversion of the force
equations turns the commanded acceleration into roll and pitch at the reference's heading."""

import math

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
