"""The state estimator's errors against what its configured sensor noise implies.

The estimator's gains are the steady-state Kalman gains for the configured noise figures, so
its error statistics are predicted before anything flies: per position axis the posterior
covariance of the (position, velocity) filter with the accelerometer as its input, per Euler
angle the posterior variance of a random walk driven by the gyro's noise and seen through the
attitude measurement, and the constant offset a gyro bias leaves in each angle (the bias is
not estimated: each period integrates ``T b`` and the correction takes back the fraction K of
the error, so the angle settles ``(1 − K) T b / K`` ahead). The predictions here are computed
by iterating the Riccati recursion, not by the estimator's own ``solve_discrete_are``, and
compared with a 20 s hover flown with the sensors' noise realized.
"""

import numpy as np
import pytest

from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import StateEstimator

T = 0.01  # control period, s
EST = StateEstimator(position_noise=0.002, attitude_noise=0.002, gyro_noise=0.005,
                     gyro_bias=(0.01, -0.005, 0.005), accel_noise=0.05, seed=7)


def _position_posterior(est):
    """Steady-state posterior covariance (2, 2) of one position axis, m and m/s, and the
    error's transition (2, 2) from one period to the next, (I − K C) A."""
    a = np.array([[1.0, T], [0.0, 1.0]])
    g = np.array([[0.5 * T * T], [T]])
    q, r = g @ g.T * est.accel_noise ** 2, est.position_noise ** 2
    p = np.eye(2) * 1e-2
    for _ in range(20_000):
        prior = a @ p @ a.T + q
        k = prior[:, :1] / (prior[0, 0] + r)
        p = prior - k @ prior[:1, :]
    return p, (np.eye(2) - k @ np.array([[1.0, 0.0]])) @ a


def _attitude_posterior(est):
    """Steady-state posterior variance (rad²) and gain of one Euler angle."""
    q, r, p = (est.gyro_noise * T) ** 2, est.attitude_noise ** 2, 1.0
    for _ in range(20_000):
        prior = p + q
        p = prior * r / (prior + r)
    return p, (p + q) / (p + q + r)


@pytest.fixture(scope="module")
def hover_errors():
    p, ref = QuadrotorParams.paper(), Hover()
    sc = Scenario(p, ref, grid=TimeGrid(20.0, T, 10), estimator=EST)
    res = run_trial(sc, make_controller("mpc", ref, p, duration=20.0))
    assert res.status.ok
    return (res.measurements - res.states[:-1])[200:]  # after the first 2 s


def test_position_and_velocity_errors_are_the_steady_state_kalman_covariance(hover_errors):
    post, _ = _position_posterior(EST)
    err = hover_errors
    # pooled over the three axes; the errors are correlated over ~1/ω_c = 0.2 s, so a 18 s
    # flight gives ~270 independent samples: a 12 % band is over 3 σ of the sample's spread
    pos, vel = np.sqrt(np.mean(err[:, 0:3] ** 2)), np.sqrt(np.mean(err[:, 6:9] ** 2))
    assert pos == pytest.approx(np.sqrt(post[0, 0]), rel=0.12), (pos, np.sqrt(post[0, 0]))
    assert vel == pytest.approx(np.sqrt(post[1, 1]), rel=0.12), (vel, np.sqrt(post[1, 1]))
    assert np.all(np.abs(err[:, 0:3].mean(axis=0)) < 0.3 * np.sqrt(post[0, 0]))


def test_attitude_errors_are_the_kalman_variance_about_the_gyro_bias_offset(hover_errors):
    var, gain = _attitude_posterior(EST)
    offset = (1.0 - gain) * T * np.asarray(EST.gyro_bias) / gain  # rad, per angle
    err = hover_errors[:, 3:6]
    # near the hover the Euler rates are the body rates, so each angle sees its own bias
    np.testing.assert_allclose(err.mean(axis=0), offset, rtol=0.1, atol=0.0)
    spread = np.sqrt(np.mean((err - err.mean(axis=0)) ** 2))
    assert spread == pytest.approx(np.sqrt(var), rel=0.12), (spread, np.sqrt(var))


def test_the_position_errors_keep_the_filter_own_bandwidth(hover_errors):
    # the errors' variance is flat about the optimal gains (a filter designed for twice the
    # accelerometer noise is within 8 %); their correlation time is not, and it is what the
    # loop sees (docs/estimation.md): lag m covariance is F^m P for the steady-state filter
    post, f = _position_posterior(EST)
    lag = 10  # periods
    want = np.diag(np.linalg.matrix_power(f, lag) @ post) / np.diag(post)  # (position, velocity)
    err = hover_errors
    for cols, w in ((slice(0, 3), want[0]), (slice(6, 9), want[1])):
        e = err[:, cols]
        got = np.sum(e[lag:] * e[:-lag]) / np.sum(e ** 2)
        assert got == pytest.approx(w, abs=0.08), (got, w)  # 2x-noise design: 0.41-0.47
