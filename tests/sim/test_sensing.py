import numpy as np
import pytest

from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial
from quadilc.sim.sensing import Latency, StateEstimator

P = QuadrotorParams.paper()
GRID = TimeGrid(2.0, 0.01, 10)


class _OnePeriodLate:
    """A controller whose command reaches the plant one period late, done by hand."""

    def __init__(self, inner, first):
        self.inner, self.name, self.control_period = inner, inner.name, inner.control_period
        self.first = first

    def begin_trial(self):
        self.inner.begin_trial()
        self.held = self.first.copy()

    def compute(self, t, state):
        u, self.held = self.held, self.inner.compute(t, state)
        return u

    def end_trial(self):
        self.inner.end_trial()

    @property
    def diagnostics(self):
        return self.inner.diagnostics


def test_a_one_period_delay_is_the_command_of_the_period_before():
    ref = Lemniscate()
    delayed = Scenario(P, ref, grid=GRID, latency=Latency(delay=0.01))
    got = run_trial(delayed, make_controller("mpc", ref, P, duration=2.0))
    by_hand = _OnePeriodLate(make_controller("mpc", ref, P, duration=2.0),
                             got.applied_inputs[0])
    want = run_trial(Scenario(P, ref, grid=GRID), by_hand)
    assert np.array_equal(got.states, want.states)
    prompt = run_trial(Scenario(P, ref, grid=GRID), make_controller("mpc", ref, P, duration=2.0))
    assert not np.array_equal(got.states, prompt.states)


def test_a_sub_period_delay_acts_within_the_period():
    ref = Lemniscate()
    half = run_trial(Scenario(P, ref, grid=GRID, latency=Latency(delay=0.005)),
                     make_controller("mpc", ref, P, duration=2.0))
    none = run_trial(Scenario(P, ref, grid=GRID), make_controller("mpc", ref, P, duration=2.0))
    full = run_trial(Scenario(P, ref, grid=GRID, latency=Latency(delay=0.01)),
                     make_controller("mpc", ref, P, duration=2.0))
    # after one period the half-delayed state lies between the prompt and the late one
    d_half = np.abs(half.states[1] - none.states[1]).max()
    d_full = np.abs(full.states[1] - none.states[1]).max()
    assert 0 < d_half < d_full


def test_jitter_is_seeded_per_trial_and_never_reorders_commands():
    lat = Latency(delay=0.02, jitter=0.015, seed=4)
    a = lat.effective_steps(500, 10, 0.01, trial=0)
    assert np.array_equal(a, lat.effective_steps(500, 10, 0.01, trial=0))
    assert not np.array_equal(a, lat.effective_steps(500, 10, 0.01, trial=1))
    assert np.all(np.diff(a) >= 0)
    delay = a - np.arange(500) * 10
    assert delay.min() >= 20 and delay.max() <= 35 and len(set(delay)) > 5


def test_bad_latency_and_estimator_settings_name_the_field():
    with pytest.raises(ValueError, match="^delay"):
        Latency(delay=-0.01)
    with pytest.raises(ValueError, match="^gyro_bias"):
        StateEstimator(gyro_bias=(0.0, 0.1))
    with pytest.raises(ValueError, match="^noise"):
        from quadilc.disturbances import MeasurementNoise

        Scenario(P, Lemniscate(), noise=MeasurementNoise(std=0.01, seed=1),
                 estimator=StateEstimator())


def test_the_estimator_tracks_the_true_state_with_noise_below_its_sensors():
    ref = Lemniscate()
    est = StateEstimator(position_noise=0.01, attitude_noise=0.01, gyro_noise=0.02,
                         accel_noise=0.2, seed=3)
    sc = Scenario(P, ref, grid=TimeGrid(5.0, 0.01, 10), estimator=est)
    res = run_trial(sc, make_controller("mpc", ref, P, duration=5.0))
    assert res.status.ok
    err = res.measurements - res.states[:-1]
    pos_rms = np.sqrt(np.mean(err[:, 0:3] ** 2))
    vel_rms = np.sqrt(np.mean(err[:, 6:9] ** 2))
    assert 0 < pos_rms < 0.01  # fused below the position sensor's own noise
    assert vel_rms < 0.1  # a finite difference of 1 cm noise at 100 Hz would be ~1.4 m/s
    assert np.sqrt(np.mean(err[:, 3:6] ** 2)) < 0.01


def test_the_attitude_gain_is_the_steady_state_kalman_gain():
    est = StateEstimator(attitude_noise=0.01, gyro_noise=0.05)
    _, gain = est.gains(0.01)
    q, r, p = (0.05 * 0.01) ** 2, 0.01 ** 2, 1.0
    for _ in range(10_000):  # the Riccati recursion of a random walk seen with noise
        p = p * r / (p + r) + q
    assert gain == pytest.approx(p / (p + r), rel=1e-9)


def test_trials_vary_in_start_clock_and_thrust_as_configured():
    from quadilc.disturbances import PaperDisturbance
    from quadilc.sim.sensing import TrialVariation

    ref = Lemniscate()
    GAINS = (0.02, 0.02, 0.02, 0.001, 0.001, 0.0001)  # noqa: N806
    var = TrialVariation(initial_scatter=0.01, start_offset=0.05, thrust_drift=-0.01, seed=2)
    sc = Scenario(P, ref, PaperDisturbance(gains=GAINS), GRID, variation=var)
    plain = Scenario(P, ref, PaperDisturbance(gains=GAINS), GRID)
    ctl = make_controller("pid", ref, P, duration=2.0)
    r0, r3 = run_trial(sc, ctl, 0), run_trial(sc, ctl, 3)
    base = run_trial(plain, ctl, 0)
    assert r0.status.ok and r3.status.ok
    dev0, off0, _ = var.realize(0)
    assert np.allclose(r0.states[0], base.states[0] + dev0)
    assert not np.allclose(r0.states[0], r3.states[0])
    # the disturbance runs on its own clock: the logged samples are shifted in time
    shifted = PaperDisturbance(gains=GAINS).realize(GRID.times[:-1] + off0)
    assert np.allclose(r0.disturbances, shifted) and abs(off0) > 0
    # a hover thrust of 4 rotors at (0.99)^3 of their force
    assert var.realize(3)[2] == pytest.approx(0.99 ** 3)
    from quadilc.plant.mixer import rotor_forces

    commanded = np.clip(rotor_forces(r3.inputs, P), 0.0, P.max_rotor_thrust).sum(axis=1)
    np.testing.assert_allclose(r3.applied_inputs[:, 0], 0.99 ** 3 * commanded, rtol=1e-12)
    with pytest.raises(ValueError, match="^thrust_drift"):
        TrialVariation(thrust_drift=-1.0)
