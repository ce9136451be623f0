"""The drift follower's trend test (identification.drift_trend): a sagging battery is
followed from the third fitted mass, a fit's scatter without trend is not read as drift."""

from __future__ import annotations

import numpy as np
import pytest

from quadilc.learning.identification import DRIFT_MIN, drift_trend


def _sagging(trials: int, per_trial: float = -0.01, scatter: float = 0.0005, seed: int = 0):
    """(trial, fitted mass) of a 0.8 kg vehicle whose thrust changes by ``per_trial`` a
    trial (the effective mass m / s), each fit off by a relative ``scatter`` (1 σ)."""
    rng = np.random.default_rng(seed)
    return tuple((float(j), 0.8 / (1.0 + per_trial) ** j * (1.0 + scatter * rng.normal()))
                 for j in range(trials))


def test_a_one_percent_sag_counts_from_the_third_fit_and_is_predicted_ahead():
    fits = _sagging(3)
    assert drift_trend(fits[:DRIFT_MIN - 1]) is None  # two fits leave nothing to test
    trend = drift_trend(fits, within=0.001 * 0.8)
    assert trend is not None
    # from the first fit to the next trial (3): about three trials of 1 %
    assert trend.change(0.0, 3.0) == pytest.approx(1.01 ** 3, abs=0.005)


def test_a_scatter_without_trend_is_not_drift():
    """The fit scatters ±2.5 % from trial to trial under gusts and noise (``realistic``)
    with a standard error within the trial ten times smaller: the test reads the line's
    residuals, so such a scatter counts as drift no more often than the test's 5 %."""
    alarms = tests = 0
    for seed in range(200):
        fits = _sagging(8, per_trial=0.0, scatter=0.025, seed=seed)
        for n in range(DRIFT_MIN, len(fits) + 1):
            tests += 1
            alarms += drift_trend(fits[:n], within=0.0025 * 0.8) is not None
    assert alarms / tests <= 0.08, alarms / tests
    # and the same scatter around a 1 %/trial sag is still found within the window
    found = sum(drift_trend(_sagging(6, scatter=0.0025, seed=s), within=0.0025 * 0.8)
                is not None for s in range(50))
    assert found >= 45, found


@pytest.mark.parametrize("per_trial", [-0.01, -0.03, 0.02])
def test_a_sag_by_a_fraction_a_trial_is_followed_without_lag(per_trial):
    """A battery that loses a fraction of its thrust every trial compounds: the effective
    mass grows geometrically, and the trend is a line in its logarithm. A line in the mass
    itself lags a geometric sag more every trial (``trial-variation``'s drift alone crept
    from 0.3 mm at trial 8 to 1.0 mm at trial 20); read in the logarithm the next
    vehicle is predicted to the fit's scatter."""
    fits = _sagging(20, per_trial=per_trial, scatter=0.0)
    for last in range(DRIFT_MIN, 20):
        trend = drift_trend(fits[:last], within=0.001 * 0.8)
        assert trend is not None
        since = fits[max(0, last - 6)][0]
        want = fits[last][1] / fits[int(since)][1]  # the next trial's vehicle
        assert trend.change(since, float(last)) == pytest.approx(want, rel=1e-9), last
