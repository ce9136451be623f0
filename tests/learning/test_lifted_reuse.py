"""Reuse between trials: a kept linearization serves a trajectory it predicts, and only that.

docs/architecture.md, "Reuse between trials": the kept model predicts the new trajectory's
positions from its own and the feedforward change; within ``REUSE_TOLERANCE`` of the
predicted change it is returned (with its Riccati factorization), else the trajectory is
linearized afresh. Rehearsals flown from exactly the same inputs are returned as flown.
"""

import numpy as np

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning import lifted, rehearsal
from quadilc.learning.controller import LearningController
from quadilc.learning.laws import LawUpdate, LearningStep, TrialRecord
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
REF = Circle()
GRID = TimeGrid(3.0, 0.01, 10)


def _scenario(gain=0.02):
    return Scenario(P, REF, PaperDisturbance(gains=(gain,) * 3 + (0.0,) * 3), GRID)


class _Keep:
    """Learns nothing: the next trial flies the same feedforward (a converged repeat)."""

    name = "keep"

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        return LawUpdate(ff, step.memory)


def _learner():
    ctl = make_controller("mpc-ilc", REF, P, duration=GRID.duration)
    assert isinstance(ctl, LearningController)
    ctl.law = _Keep()
    return ctl


def _fly(ctl, scenario, trial, feedforward=None):
    if feedforward is not None:
        ctl.feedforward[:] = feedforward
    assert run_trial(scenario, ctl, trial=trial).status.ok
    return ctl.last_record


def test_a_converged_repeat_reuses_the_linearization_and_its_factorization():
    ctl = _learner()
    first = ctl.linearize(_fly(ctl, _scenario(), 0))
    solver = lifted.NormOptimalSolver.factor(first, 1e-6, 5e-3)
    again = _fly(ctl, _scenario(), 1)
    model = ctl.linearize(again)
    assert model is first
    assert lifted.NormOptimalSolver.factor(model, 1e-6, 5e-3).gains is solver.gains
    # other weights: factored afresh on the same model
    assert lifted.NormOptimalSolver.factor(model, 1e-5, 5e-3).gains is not solver.gains
    lifted.forget(ctl.feedback)
    fresh = ctl.linearize(again)
    assert fresh is not first
    np.testing.assert_array_equal(fresh.a, first.a)


def test_a_dropped_model_is_freed_without_the_cyclic_collector():
    """Its factorization must not tie it in a cycle (each model is 1.4 GB at 200k samples)."""
    import gc
    import weakref

    model = lifted.LTVModel(np.zeros((50, 4, 4)), np.ones((50, 4, 1)))
    lifted.NormOptimalSolver.factor(model, 1e-6, 5e-3)
    gone = weakref.ref(model)
    gc.disable()
    try:
        del model
        assert gone() is None
    finally:
        gc.enable()


def test_a_small_learning_step_keeps_the_model_that_predicts_it():
    """The trajectory moved, by a step the kept model predicts (linear range): reused, and
    the reused model predicts a further step like a fresh one would."""
    ctl = _learner()
    rec = _fly(ctl, _scenario(), 0)
    first = ctl.linearize(rec)
    t = np.arange(rec.steps) * rec.control_period
    step = np.zeros_like(rec.feedforward)
    step[:, 0] = 0.02 * np.sin(2.0 * np.pi * t / GRID.duration)  # 2 cm/s², smooth
    moved = _fly(ctl, _scenario(), 1, rec.feedforward + step)
    assert np.abs(moved.states[:, 0] - rec.states[:, 0]).max() > 1e-4  # it did move
    assert ctl.linearize(moved) is first
    lifted.forget(ctl.feedback)
    fresh = ctl.linearize(moved)
    p_kept, p_fresh = first.apply(step), fresh.apply(step)
    assert np.linalg.norm(p_kept - p_fresh) <= 2 * lifted.REUSE_TOLERANCE * np.linalg.norm(
        p_fresh)


def test_a_trajectory_moved_by_what_the_model_cannot_predict_is_linearized_afresh():
    """Another disturbance with the same feedforward: the kept model predicts no change, the
    trajectory changed, so it is not reused."""
    ctl = _learner()
    first = ctl.linearize(_fly(ctl, _scenario(0.02), 0))
    other = ctl.linearize(_fly(ctl, _scenario(0.03), 1))
    assert other is not first
    # a feedback rebuilt (another model) keeps nothing of the old one's
    ctl.set_feedback_model(P)
    assert ctl.linearize(_fly(ctl, _scenario(0.03), 2)) is not other


def test_a_rehearsal_flown_again_from_the_same_inputs_is_the_one_flown():
    ctl = _learner()
    rec = _fly(ctl, _scenario(), 0)
    d = rehearsal.disturbance_estimate(rec.states, rec.commands, P, rec.control_period)
    start = (rec.states[0], rec.controller_states[0])
    one = rehearsal.fly(ctl.feedback, P, start, rec.feedforward, d)
    assert rehearsal.fly(ctl.feedback, P, start, rec.feedforward.copy(), d.copy()) is one
    assert not one.states.flags.writeable
    nudged = rec.feedforward.copy()
    nudged[5, 1] += 1e-9
    assert rehearsal.fly(ctl.feedback, P, start, nudged, d) is not one
    rehearsal._FLOWN.pop(ctl.feedback)
    again = rehearsal.fly(ctl.feedback, P, start, rec.feedforward, d)
    assert again is not one
    np.testing.assert_array_equal(again.states, one.states)
    np.testing.assert_array_equal(again.controller_states, one.controller_states)


def test_a_rehearsal_asked_with_other_plant_substeps_is_flown_afresh():
    """The plant's RK4 substeps are one of the inputs a rehearsal is flown from: the same
    feedforward rehearsed with finer or coarser substeps is not the flight kept from the
    first (a finer one is not served by a coarser flight, nor the reverse)."""
    ctl = _learner()
    rec = _fly(ctl, _scenario(), 0)
    d = rehearsal.disturbance_estimate(rec.states, rec.commands, P, rec.control_period)
    start = (rec.states[0], rec.controller_states[0])
    one = rehearsal.fly(ctl.feedback, P, start, rec.feedforward, d, plant_substeps=10)
    for substeps in (20, 5):
        other = rehearsal.fly(ctl.feedback, P, start, rec.feedforward, d,
                              plant_substeps=substeps)
        assert other is not one, substeps
        assert other.finite
    assert rehearsal.fly(ctl.feedback, P, start, rec.feedforward, d, plant_substeps=10) is one
