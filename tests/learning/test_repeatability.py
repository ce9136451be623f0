"""The split of a trial's error into what repeats and what does not, and the step it allows."""

import numpy as np
import pytest

from quadilc.learning.repeatability import split

N = 2001


def _trials(repeating_rms, noise_rms, seed=0):
    """A repeating error and two independent noise realizations on top, (N, 3) m each."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, N)[:, None]
    c = repeating_rms * np.sqrt(2.0 / 3.0) * np.sin(2 * np.pi * 0.3 * t + np.arange(3))
    n = noise_rms / np.sqrt(3.0) * rng.standard_normal((2, N, 3))
    return c, n


def test_a_prediction_that_carries_the_last_noise_forward_measures_the_noise():
    c, n = _trials(0.004, 0.003)
    # the step removed nothing: the prediction is the last trial's error
    got = split(c + n[1], c + n[0])
    assert got.nonrepeating_rms == pytest.approx(0.003, rel=0.05)
    assert got.repeating_rms == pytest.approx(0.004, rel=0.05)
    # the Wiener fraction C / (C + nu) = 16 / 25
    assert got.step_fraction == pytest.approx(16 / 25, abs=0.03)


def test_an_exact_prediction_allows_the_full_step_and_noise_alone_none():
    c, n = _trials(0.004, 0.003)
    assert split(c, c).step_fraction == 1.0 and split(c, c).nonrepeating == 0.0
    assert split(n[1], n[0]).step_fraction < 0.05  # nothing repeats: nothing to learn
    assert split(np.zeros((N, 3)), np.zeros((N, 3))).step_fraction == 1.0


def test_the_fraction_minimizes_the_next_trial_s_expected_error():
    # e' = (1 - a) c - a n_j + n_{j+1}: the expected next Sigma e^2 over many draws
    c, _ = _trials(0.004, 0.0)
    rng = np.random.default_rng(1)
    n = 0.003 / np.sqrt(3.0) * rng.standard_normal((3, N, 3))
    a_star = split(c + n[1], c + n[0]).step_fraction
    alphas = np.linspace(0.0, 1.0, 21)
    expected = [(1 - a) ** 2 * np.sum(c ** 2) + (a ** 2 + 1) * np.sum(n[2] ** 2)
                for a in alphas]
    assert abs(alphas[int(np.argmin(expected))] - a_star) <= 0.1
    # the full step is worse than the fraction by the noise it learns
    assert expected[-1] > (1 - a_star) ** 2 * np.sum(c ** 2) + (a_star ** 2 + 1) * np.sum(
        n[2] ** 2)


def test_a_prediction_of_another_shape_or_not_finite_is_refused_naming_it():
    c, n = _trials(0.004, 0.003)
    with pytest.raises(ValueError, match="predicted"):
        split(c, c[:-1])
    # a longer prediction, or an error of one row that would broadcast against it
    with pytest.raises(ValueError, match="predicted: shape"):
        split(c[:-1], c)
    with pytest.raises(ValueError, match="predicted: shape"):
        split(c[:1], c)
    bad = c.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="predicted"):
        split(c, bad)


def test_a_prediction_that_misses_by_more_than_the_error_leaves_no_repeating_part():
    """Half the squared miss can exceed the trial's whole error (a prediction that was far
    off): nothing is then counted as repeating, its RMS is 0 (not a NaN), and no step is
    worth taking."""
    c, n = _trials(0.004, 0.003)
    got = split(n[1], n[1] + 10.0 * c)  # a miss of 10 c against an error of the noise alone
    assert got.nonrepeating > got.total > 0.0
    assert got.repeating_rms == 0.0
    assert got.step_fraction == 0.0
    assert got.nonrepeating_rms > 0.0
