"""``mpc-ilc`` where the trials do not repeat exactly: latency with jitter and a state
estimator on noisy sensors (``configs/vehicle.toml``, issue 15 item 2: "never worse than
the previous trial"), and the step the learning controller takes there.

A frozen converged feedforward, flown again on fresh noise, scatters by ±10 % (the
non-repeating error is low-frequency: few degrees of freedom over a 20 s flight), so at
that floor no learning can be monotone within 2 %; what must hold is that learning does
not make a trial worse while it is above the floor, and that an uptick at the floor stays
within the floor's own scatter (docs/learning.md, "Learning less of what does not repeat").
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


def _floor(scenario, learned, flights):
    """3-D RMSE (m) of ``learned``'s feedforward flown frozen on fresh noise."""
    frozen = LearningController(learned.feedback, _Frozen(), learned.steps,
                                safety=SafetySettings(enabled=False))
    frozen.feedforward[:] = learned.feedforward
    return [run_trial(scenario, frozen, trial=j).rmse_3d() for j in range(50, 50 + flights)]


@pytest.mark.parametrize("initial", ["trim", "reference"])
def test_mpc_ilc_under_latency_and_estimation_is_never_worse_above_its_floor(initial):
    # "trim" is the shipped config; "reference" keeps a start transient no feedforward
    # removes, a higher floor and the one on which a full step learned noise (7.3 -> 7.7 mm)
    sc = replace(VEHICLE.scenario, initial=initial)
    ctl = VEHICLE.controller("mpc-ilc")
    rmse = [run_trial(sc, ctl, trial=j).rmse_3d() for j in range(10)]
    top = max(_floor(sc, ctl, 6))
    for j in range(1, 10):
        if rmse[j - 1] > top:  # above the floor: learning must not make it worse
            assert rmse[j] <= TOLERANCE * rmse[j - 1], (j, rmse, top)
        else:  # at the floor: within its scatter
            assert rmse[j] <= TOLERANCE * top, (j, rmse, top)
    assert rmse[4] <= 0.010, rmse  # issue 15's figure for learning on a vehicle, trial 5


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
