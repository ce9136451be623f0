"""The learning controller's bookkeeping: which memory it keeps, what it reports, and what it
learns from a trial with gaps or a trial too short to learn from."""

import dataclasses

import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.laws import LawUpdate, PaperTanhLaw
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.faults import MeasurementDropout
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

P = QuadrotorParams.paper()
REF = Circle()
DIST = PaperDisturbance(gains=(0.02,) * 3 + (0,) * 3)
SCENARIO = Scenario(params=P, reference=REF, grid=TimeGrid(3.0, 0.01, 10), disturbance=DIST)


def _diverging(safety):
    fb = make_controller("mpc", REF, P, duration=3.0)
    return LearningController(fb, PaperTanhLaw(reading="trial"), fb.steps, safety=safety)


def test_compared_with_the_best_a_rollback_restores_the_best_trial_s_memory():
    # the second trial is worse than the first but within the limit, the third beyond it
    ctl = _diverging(SafetySettings(growth_limit=2.5, compare="best"))
    results = [run_trial(SCENARIO, ctl, trial=j) for j in range(6)]
    r3 = np.array([r.rmse_3d() for r in results])
    rolled = [r.diagnostics.rolled_back for r in results]
    assert any(rolled), r3
    j = rolled.index(True)
    assert j >= 2 and r3[1] > r3[0], r3  # a worse trial was learned from before it
    # the deterministic disturbance: the best memory flies the best trial again, exactly
    assert r3[j + 1] == pytest.approx(r3[:j].min(), rel=1e-9), r3
    assert results[j + 1].diagnostics.learning_gain == 0.5


def test_trials_and_events_are_counted_in_order():
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    for j in range(3):
        run_trial(SCENARIO, ctl, trial=j)
        assert ctl.trials_done == j + 1
    assert [e.trial for e in ctl.events] == [0, 1, 2]
    assert all(not e.rolled_back and e.gain_scale == 1.0 for e in ctl.events)
    assert [e.rmse for e in ctl.events] == sorted((e.rmse for e in ctl.events), reverse=True)


@pytest.mark.parametrize("enabled", [True, False])
def test_a_trial_too_short_to_learn_from_changes_nothing_and_is_no_rollback(enabled):
    short = Scenario(params=P, reference=REF, grid=TimeGrid(3.0, 0.01, 10), initial="rest",
                     bounds=SafetyBounds(stop_distance=0.002))
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    ctl.safety = SafetySettings(enabled=enabled)
    res = run_trial(short, ctl)
    assert len(res.times) < 10  # stopped within a few periods
    assert ctl.last_record is None
    assert not res.diagnostics.rolled_back and res.diagnostics.learning_gain == 1.0
    assert not ctl.events[0].rolled_back
    assert np.all(ctl.feedforward == 0.0)


def test_a_sensor_dropout_is_bridged_and_learning_goes_on():
    sc = Scenario(params=P, reference=REF, grid=TimeGrid(3.0, 0.01, 10), disturbance=DIST,
                  faults=(MeasurementDropout(start=1.0, end=1.1, mode="nan"),))
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    r3 = []
    for j in range(3):
        r3.append(run_trial(sc, ctl, trial=j).rmse_3d())
        assert np.all(np.isfinite(ctl.feedforward))
        assert np.all(np.isfinite(ctl.last_record.states))
    assert r3[2] < 0.5 * r3[0], r3


@pytest.mark.parametrize("learn_partial", [True, False])
def test_a_stopped_trial_is_learned_from_over_the_part_flown_only_if_asked(learn_partial):
    from quadilc.sim.faults import GustBurst

    sc = Scenario(params=P, reference=REF, grid=TimeGrid(3.0, 0.01, 10),
                  faults=(GustBurst(start=1.0, end=1.5, force=(3.0, 0.0, 0.0)),),
                  bounds=SafetyBounds(stop_distance=0.1))
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    ctl.safety = SafetySettings(learn_partial=learn_partial)
    first = run_trial(sc, ctl, trial=0)
    flown = len(first.times) - 1
    assert first.status.kind.value == "stopped" and 10 < flown < ctl.steps
    if not learn_partial:
        assert ctl.last_record is None and np.all(ctl.feedforward == 0.0)
        return
    rec = ctl.last_record
    assert rec.steps == flown - 1 or rec.steps == flown
    changed = np.flatnonzero(np.any(ctl.feedforward != 0.0, axis=1))
    assert changed.size and changed.max() < rec.steps  # nothing past the part flown
    horizons = [flown] + [len(run_trial(sc, ctl, trial=j).times) - 1 for j in (1, 2)]
    assert horizons[2] > horizons[0], horizons  # the usable horizon grows


def test_the_record_s_last_error_repeats_the_last_measured_one():
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    run_trial(SCENARIO, ctl)
    rec = ctl.last_record
    assert rec.error.shape == (ctl.steps + 1, 3)
    assert np.array_equal(rec.error[-1], rec.error[-2])
    assert np.array_equal(rec.error_rate[-1], rec.error_rate[-2])


@pytest.mark.parametrize("delta", [-1, 1])
def test_a_learning_length_other_than_the_feedback_s_is_refused(delta):
    fb = make_controller("mpc", REF, P, duration=3.0)
    with pytest.raises(ValueError, match="steps"):
        LearningController(fb, PaperTanhLaw(), fb.steps + delta)


@pytest.mark.parametrize("gap", ["skipped period", "dropouts"])
def test_a_trial_with_gaps_is_neither_learned_from_nor_rolled_back(gap):
    """conventions.md: a trial with a skipped period in the middle is not learned from; it
    says nothing about the memory either, so the memory and the step size stay as they
    were (a rollback would throw the last step away and halve every later one)."""
    from quadilc.sim.runner import initial_state

    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    for j in range(2):
        run_trial(SCENARIO, ctl, trial=j)
    ff, events = ctl.feedforward.copy(), len(ctl.events)
    x = initial_state(P, REF, "reference")
    ctl.begin_trial()
    for k in range(ctl.steps):
        if gap == "skipped period" and k == 150:
            continue
        bad = gap == "dropouts" and 100 <= k < 145  # 15 % of the samples
        ctl.compute(k * 0.01, np.full(12, np.nan) if bad else x)
    ctl.end_trial()
    event = ctl.events[events]
    assert not event.rolled_back and event.gain_scale == 1.0
    assert np.array_equal(ctl.feedforward, ff)
    assert ctl.diagnostics.learning_step == 0.0  # said in the results, not silent
    # and the next trial flies the memory it had, learning on from it
    assert run_trial(SCENARIO, ctl, trial=3).rmse_3d() < 1.02 * ctl.events[events - 1].rmse


class _LearnsNothing:
    name = "nothing"

    def update(self, ff, record, step):
        return LawUpdate(ff, step.memory)


def test_the_step_learned_after_each_trial_is_reported():
    """``diagnostics.learning_step``: the RMS change made to the feedforward for the next
    trial; None for feedback alone. A learner that finds nothing to learn says 0, and the
    CLI's progress line says so."""
    from quadilc.cli import _trial_line

    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    first = run_trial(SCENARIO, ctl, trial=0)
    assert first.diagnostics.learning_step > 0.0
    assert np.isclose(first.diagnostics.learning_step, np.sqrt(np.mean(ctl.feedforward ** 2)))
    assert "no learning step" not in _trial_line("mpc-ilc", first, 3)
    assert run_trial(SCENARIO, make_controller("mpc", REF, P, duration=3.0)
                     ).diagnostics.learning_step is None
    stuck = make_controller("mpc-ilc", REF, P, duration=3.0)
    stuck.identification = None  # no rehearsal: the law's step is the one taken
    stuck.law = _LearnsNothing()
    nothing = run_trial(SCENARIO, stuck, trial=0)
    assert nothing.diagnostics.learning_step == 0.0
    assert "no learning step found for the next trial" in _trial_line("mpc-ilc", nothing, 3)


def _fly_by_hand(ctl, periods):
    """A user's own loop through the contract, ended after ``periods`` periods; the trial
    starts level and still at the origin, off the circle (its start is its worst part)."""
    from quadilc.plant.integrators import rk4_period

    ctl.begin_trial()
    x, rotor, d = np.zeros(12), np.full(4, P.weight / 4), np.zeros((21, 6))
    for k in range(periods):
        x, rotor = rk4_period(P, x, rotor, ctl.compute(k * 0.01, x), d, 0.001)
    ctl.end_trial()
    return ctl.events[-1]


@pytest.mark.parametrize("saved", [False, True])
def test_a_trial_ended_early_is_judged_over_the_part_it_flew(tmp_path, saved):
    ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
    whole = _fly_by_hand(ctl, ctl.steps).rmse
    if saved:  # what the monitor compares with crosses a saved memory too
        ctl.save(tmp_path / "m.npz")
        ctl = make_controller("mpc-ilc", REF, P, duration=3.0)
        ctl.load(tmp_path / "m.npz")
    part = _fly_by_hand(ctl, 100)
    # the first second, the start's transient, flown after one learning step: worse than
    # the whole first trial by more than the monitor allows, but better than that trial
    # over the same second; the step is kept, not rolled back
    assert part.rmse > ctl.safety.growth_limit * whole
    assert not part.rolled_back and part.gain_scale == 1.0


def test_a_trial_after_which_the_feedback_is_re_modelled_reports_its_own_counts():
    # mpc-ilc-adaptive gives its feedback the identified mass: 30 % off here, so the loop is
    # rebuilt at the end of the first trial, and that trial's counts must survive it
    heavier = dataclasses.replace(P, mass=1.3 * P.mass)
    sc = Scenario(params=heavier, reference=REF, grid=TimeGrid(3.0, 0.01, 10),
                  disturbance=DIST)
    ctl = make_controller("mpc-ilc-adaptive", REF, P, duration=3.0)
    res = run_trial(sc, ctl)
    assert ctl.feedback.model.mass != P.mass  # re-modelled
    assert res.diagnostics.steps == ctl.steps
    assert res.diagnostics.learning_step is not None
