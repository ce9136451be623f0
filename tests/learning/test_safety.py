"""The learning safety monitor: off, a diverging law shows its divergence; on, it is caught."""

import numpy as np

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.laws import PaperTanhLaw
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
REF = Circle()
SCENARIO = Scenario(params=P, reference=REF, grid=TimeGrid(3.0, 0.01, 10),
                    disturbance=PaperDisturbance(gains=(0.02,) * 3 + (0,) * 3))


def test_the_literal_paper_law_without_safety_diverges_trial_after_trial():
    ctl = make_controller("mpc-ilc-paper", REF, P, duration=3.0)
    assert not ctl.safety.enabled
    results, feedforwards = [], []
    for j in range(5):
        results.append(run_trial(SCENARIO, ctl, trial=j))
        feedforwards.append(ctl.feedforward.copy())
    r3 = np.array([r.rmse_3d() for r in results])
    assert np.all(np.diff(r3) > 0), r3  # every trial worse than the one before
    assert r3[-1] > 3 * r3[0], r3
    assert not any(r.diagnostics.rolled_back for r in results)
    assert all(r.diagnostics.learning_gain == 1.0 for r in results)
    # every trial learned something new: nothing was frozen or restored
    for a, b in zip(feedforwards, feedforwards[1:], strict=False):
        assert not np.array_equal(a, b)


def test_the_same_law_with_safety_on_rolls_back_and_stays_near_its_best():
    safety = SafetySettings(growth_limit=1.2)
    fb = make_controller("mpc", REF, P, duration=3.0)
    ctl = LearningController(fb, PaperTanhLaw(reading="trial"), fb.steps, safety=safety)
    results = [run_trial(SCENARIO, ctl, trial=j) for j in range(6)]
    r3 = np.array([r.rmse_3d() for r in results])
    rolled = [r.diagnostics.rolled_back for r in results]
    assert any(rolled)
    assert results[-1].diagnostics.learning_gain < 1.0
    # a trial that follows a rollback flies the best memory again: no worse than the limit
    for j in range(1, len(r3)):
        if rolled[j - 1]:
            assert r3[j] <= safety.growth_limit * r3[:j].min() + 1e-9, r3
