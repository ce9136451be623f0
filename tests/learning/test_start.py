"""A learning controller's correction for a trial's own start (``[start]``,
:mod:`quadilc.learning.start`): the transient a scattered start sets, predicted by the lifted
model and cancelled by a feedforward computed from the first measured state, not learned."""

import numpy as np
import pytest

from _contract import ThroughTheContract
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.config import ConfigError, parse_config
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.laws import LawUpdate
from quadilc.learning.lifted import LTVModel
from quadilc.learning.start import StartSettings, free_response, start_correction, start_deviation
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle, Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import TrialVariation

P = QuadrotorParams.paper()
#: configs/trial-variation.toml's scatter: 1 cm, 5 mrad, 2 cm/s, 10 mrad/s (σ per axis)
SCATTER = (0.01,) * 3 + (0.005,) * 3 + (0.02,) * 3 + (0.01,) * 3
DISTURBANCE = PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 2 + (0.00011,))


def scenario(ref, scatter=SCATTER):
    return Scenario(P, ref, DISTURBANCE, TimeGrid(3.0, 0.01, 10), initial="trim",
                    variation=TrialVariation(initial_scatter=scatter, seed=7))


CORRECTED = StartSettings()


def learner(ref, start=CORRECTED, law=None):
    ctl = make_controller("mpc-ilc", ref, P, duration=3.0)
    if law is not None:
        ctl = LearningController(ctl.feedback, law, ctl.steps,
                                 safety=SafetySettings(enabled=False))
    ctl.start = start
    return ctl


def rms(y, first=0):
    return float(np.sqrt(np.mean(np.sum(y[first:] ** 2, axis=1))))


def test_the_correction_cancels_the_transient_the_model_predicts():
    ctl = learner(Lemniscate())
    run_trial(scenario(Lemniscate()), ctl, 0)
    model = ctl._start_model
    assert model is not None and model.steps == ctl.steps
    deviation = np.zeros(model.a.shape[1])
    deviation[:12] = SCATTER
    free = free_response(model, deviation)
    assert np.array_equal(free[0], deviation[:3])  # the start itself cannot be changed
    corrected = free + model.apply(start_correction(model, deviation,
                                                    ctl.law.regularization,
                                                    ctl.law.smoothness))
    # after the first half second the feedback alone is still rejecting it (12 mm RMS);
    # the correction removes most of it there (measured to 1.1 mm) and lowers the whole
    assert rms(corrected, 50) < 0.25 * rms(free, 50)
    assert rms(corrected) < 0.75 * rms(free)


@pytest.mark.parametrize("ref", [Lemniscate(), Circle()], ids=["lemniscate", "circle"])
def test_a_scattered_start_is_flown_better_on_the_same_draws(ref):
    # the same six draws of the start, with and without the correction: from the second
    # trial (a mean start and a model to predict by) no trial is worse, and the error the
    # scatter leaves falls by a third in mean square at least (measured: about half)
    sc = scenario(ref)
    plain, corrected = learner(ref, None), learner(ref)
    off = [run_trial(sc, plain, j).rmse_3d() for j in range(6)]
    on = [run_trial(sc, corrected, j).rmse_3d() for j in range(6)]
    assert on[0] == off[0]  # nothing to correct by before one trial is learned
    assert all(a <= b for a, b in zip(on[1:], off[1:], strict=True)), (on, off)
    assert np.sum(np.square(on[1:])) < (2 / 3) * np.sum(np.square(off[1:])), (on, off)


def test_a_start_that_does_not_scatter_flies_bit_for_bit_as_without():
    sc = scenario(Lemniscate(), scatter=0.0)
    plain, corrected = learner(Lemniscate(), None), learner(Lemniscate())
    for j in range(3):
        a, b = run_trial(sc, plain, j), run_trial(sc, corrected, j)
        assert np.array_equal(a.states, b.states)
    assert not np.any(corrected._correction)


class _Frozen:
    """A law that keeps the feedforward it flew."""

    name = "frozen"
    regularization, smoothness = 1e-6, 5e-3

    def update(self, ff, record, step):
        step.linearize(record)  # the model the next start is corrected by
        return LawUpdate(ff.copy(), step.memory)

    def lifted(self, pos, vel, record, later=False):
        raise NotImplementedError


def test_the_correction_is_flown_but_never_learned():
    # a law that learns nothing keeps the memory as it was although every trial flew a
    # corrected feedforward: the correction is this trial's, not the next one's
    ctl = learner(Lemniscate(), law=_Frozen())
    sc = scenario(Lemniscate())
    corrections = []
    for j in range(3):
        run_trial(sc, ctl, j)
        corrections.append(np.abs(ctl._correction).max())
        assert not np.any(ctl.feedforward), j
    assert corrections[0] == 0.0 and min(corrections[1:]) > 0.0, corrections


def test_the_start_section_is_read_and_checked():
    base = {"reference": {"type": "lemniscate"}, "grid": {"duration": 1.0},
            "experiment": {"controllers": ["mpc-ilc"], "trials": 2}}
    cfg = parse_config({**base, "start": {}})
    assert cfg.start == StartSettings() and cfg.controller("mpc-ilc").start == cfg.start
    assert parse_config(base).controller("mpc-ilc").start is None
    with pytest.raises(ConfigError, match=r"^start\.after: must be >= 1, got 0$"):
        parse_config({**base, "start": {"after": 0}})
    with pytest.raises(ConfigError, match=r"^start\.when: unknown key"):
        parse_config({**base, "start": {"when": 1}})


def test_the_compiled_trial_corrects_its_start_as_the_python_loop_does():
    # compiled, the trial pauses after period 0 for the correction; through compute() it is
    # made when period 1 is asked for: the same feedforward from period 1 on, bit for bit
    sc = scenario(Lemniscate())
    compiled, python = learner(Lemniscate()), learner(Lemniscate())
    for j in range(3):
        a, b = run_trial(sc, compiled, j), run_trial(sc, ThroughTheContract(python), j)
        assert np.array_equal(a.states, b.states), j
    assert np.any(compiled._correction)
    assert np.array_equal(compiled._correction, python._correction)


def test_a_yaw_that_scatters_across_the_cut_deviates_by_its_scatter():
    # a vehicle that starts at yaw ±π: its starts differ by 0.02 rad, not by 2π − 0.02
    # (the correction would answer a deviation of a whole turn)
    a, b = np.zeros(12), np.zeros(12)
    a[5], b[5] = np.pi - 0.01, -np.pi + 0.01
    mean = start_deviation(a, np.zeros(12))  # the running mean, as the controller keeps it
    mean += start_deviation(b, mean) / 2
    assert start_deviation(b, mean)[5] == pytest.approx(0.01)
    assert start_deviation(a, mean)[5] == pytest.approx(-0.01)
    assert np.array_equal(start_deviation(a, mean)[:5], np.zeros(5))


@pytest.mark.parametrize("shape", [(13,), (15,), (20,), (14, 1)],
                         ids=["short", "long", "longer", "column"])
def test_a_deviation_of_another_shape_than_the_lifted_state_is_refused_naming_it(shape):
    """The initial deviation must be the lifted state's (n,): one entry short, too long or
    a column is refused with one line naming ``deviation``, not propagated as a
    broadcasting error or a silently reshaped response."""
    n, steps = 14, 5
    model = LTVModel(np.tile(np.eye(n), (steps, 1, 1)), np.zeros((steps, n, 3)))
    assert free_response(model, np.ones(n)).shape == (steps + 1, 3)
    with pytest.raises(ValueError, match=rf"^deviation: expected shape \({n},\), got"):
        free_response(model, np.ones(shape))
