"""``mpc-ilc`` where the trials do not repeat exactly: latency with jitter and a state
estimator on noisy sensors (``configs/vehicle.toml``, issue 15 item 2: "never worse than
the previous trial"), and the step the learning controller takes there.

A frozen converged feedforward, flown again on fresh noise, scatters by 6-10 % (the
non-repeating error is low-frequency: few degrees of freedom over a 20 s flight), so at
that floor no learning can be monotone within 2 % from one noise draw to the next. What
learning decides is the feedforward; so on the shipped config every trial is checked against
the previous trial's feedforward flown on the *same* draw (the step never makes a trial more
than 2 % worse), and across draws an uptick at the floor stays within the floor's own scatter
(docs/learning.md, "Learning less of what does not repeat"; docs/estimation.md).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadilc.experiments.config import load_config
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.laws import LawUpdate
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import StateEstimator, TrialVariation

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
VEHICLE = load_config(CONFIGS / "vehicle.toml")
TOLERANCE = 1.02  # the 2 %


class _Frozen:
    """A law that keeps the feedforward: the floor of what was learned."""

    name = "frozen"

    def update(self, ff, record, step):
        return LawUpdate(ff.copy(), step.memory)

    def lifted(self, pos, vel, record, later=False):
        raise NotImplementedError


def _frozen(learned):
    frozen = LearningController(learned.feedback, _Frozen(), learned.steps,
                                safety=SafetySettings(enabled=False))
    frozen.feedforward[:] = learned.feedforward
    return frozen


def _floor(scenario, learned, flights):
    """3-D RMSE (m) of ``learned``'s feedforward flown frozen on fresh noise."""
    frozen = _frozen(learned)
    return [run_trial(scenario, frozen, trial=j).rmse_3d() for j in range(50, 50 + flights)]


def test_no_step_makes_a_trial_worse_than_the_last_feedforward_on_the_same_noise():
    # the shipped config: trial j flown with the step learned from trial j - 1, against the
    # feedforward of trial j - 1 flown on trial j's own noise draw (latency jitter and sensor
    # noise alike), so the draw's scatter cancels and what is left is the step's doing.
    # Measured 0.99-1.006 at the floor on three experiment seeds; a step taken on the last
    # trial's noise shows here (the reference start: 1.014-1.055 at trials 7-10).
    sc = VEHICLE.scenario
    ctl = VEHICLE.controller("mpc-ilc")
    previous = _frozen(ctl)
    rmse, same_draw = [], []
    for j in range(10):
        flown = ctl.feedforward.copy()
        rmse.append(run_trial(sc, ctl, trial=j).rmse_3d())
        if j > 0:
            same_draw.append(run_trial(sc, previous, trial=j).rmse_3d())
        previous.feedforward[:] = flown
    for j in range(1, 10):
        assert rmse[j] <= TOLERANCE * same_draw[j - 1], (j, rmse, same_draw)
    assert rmse[4] <= 0.010, rmse  # issue 15's figure for learning on a vehicle, trial 5


def test_mpc_ilc_from_the_reference_start_is_never_worse_above_its_floor():
    # the reference start keeps a start transient no feedforward removes, a higher floor and
    # the one on which a full step learned noise (7.3 -> 7.7 mm); across draws: above the
    # floor learning must not make a trial worse, at the floor within its scatter
    sc = replace(VEHICLE.scenario, initial="reference")
    ctl = VEHICLE.controller("mpc-ilc")
    rmse = [run_trial(sc, ctl, trial=j).rmse_3d() for j in range(10)]
    top = max(_floor(sc, ctl, 6))
    for j in range(1, 10):
        if rmse[j - 1] > top:  # above the floor: learning must not make it worse
            assert rmse[j] <= TOLERANCE * rmse[j - 1], (j, rmse, top)
        else:  # at the floor: within its scatter
            assert rmse[j] <= TOLERANCE * top, (j, rmse, top)
    assert rmse[4] <= 0.010, rmse


def test_the_step_is_the_full_one_where_everything_repeats_and_less_under_noise():
    p, ref = QuadrotorParams.paper(), Circle()
    exact = Scenario(params=p, reference=ref, grid=TimeGrid(3.0, 0.01, 10))
    noisy = replace(exact, estimator=StateEstimator(position_noise=0.01, accel_noise=0.5))
    fractions = []
    for sc in (exact, noisy):
        ctl = make_controller("mpc-ilc", ref, p, duration=3.0)
        results = [run_trial(sc, ctl, trial=j) for j in range(3)]
        rep = ctl.repeatability
        assert rep is not None and np.isfinite(rep.nonrepeating)
        assert results[-1].diagnostics.repeating_error == pytest.approx(rep.repeating_rms)
        fractions.append(rep.step_fraction)
    assert fractions[0] > 0.9 and fractions[1] < fractions[0], fractions


class _Worsening:
    """A law whose every step adds a bias (m/s²): each learned trial is worse."""

    name = "worsening"

    def __init__(self, bias):
        self.bias = bias

    def update(self, ff, record, step):
        return LawUpdate(ff + self.bias * step.gain_scale, step.memory)

    def lifted(self, pos, vel, record, later=False):
        raise NotImplementedError


@pytest.mark.parametrize(("drift", "bias"), [(0.0, 0.5), (-0.1, 1e-3)])
def test_a_rollback_whose_retry_does_no_better_gives_the_gain_back(drift, bias):
    p, ref = QuadrotorParams.paper(), Circle()
    sc = Scenario(params=p, reference=ref, grid=TimeGrid(3.0, 0.01, 10),
                  variation=TrialVariation(thrust_drift=drift))
    fb = make_controller("mpc", ref, p, duration=3.0)
    ctl = LearningController(fb, _Worsening(bias), fb.steps)
    rmse = [run_trial(sc, ctl, trial=j).rmse_3d() for j in range(3)]
    rolled = [e.rolled_back for e in ctl.events]
    assert rolled == [False, True, False], (rolled, rmse)
    if drift == 0.0:  # the restored feedforward flies the first trial again: the step was bad
        assert rmse[2] < rmse[1] and ctl.events[2].gain_scale == 0.5
    else:  # the step did little, the vehicle lost 10 % of its thrust: the retry is no better
        assert rmse[2] >= rmse[1] and ctl.events[2].gain_scale == 1.0, rmse
