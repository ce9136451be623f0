"""What stands between the vehicle and the controller: sensors, a state estimator, latency.

By default a controller reads the true 12-state plus optional white noise
(:class:`~quadilc.disturbances.MeasurementNoise`). A vehicle gives less:

- :class:`Latency` — the time from sampling the sensors to the rotors acting on the command
  (sensor-to-actuator delay, s) with a random jitter per period (uniform in [0, jitter], s),
  resolved to plant steps. The closed loop applies each command from its *effective* time on
  (the previous command holds until then); a delay is a delay wherever it sits in the loop,
  so one input delay models the whole chain. Commands never overtake each other.
- :class:`StateEstimator` — noisy sensors (position and attitude from a motion-capture-like
  system, body rates from a gyro with a constant bias, the change of velocity over a period
  from an accelerometer) fused by a fixed-gain Kalman filter per position axis (position and
  velocity, the accelerometer as input) and a complementary filter per Euler angle (the gyro
  integrated, corrected towards the measured angle). The gains are the steady-state Kalman
  gains of those models for the stated noise levels (``scipy.linalg.solve_discrete_are``), so
  nothing is tuned by hand. The controller receives the estimate as its 12-state: positions,
  Euler angles, velocities and the Euler-angle rates of the bias-uncorrected gyro rates.
  What the configured noise implies for the errors (posterior covariance, the bias's
  offset in the angles) and what those errors cost in the loop: docs/estimation.md.

Both are realized per trial (their randomness seeded by ``[seed, trial]``) into kernel
bundles that :mod:`quadilc.sim.loop` reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from scipy.linalg import solve_discrete_are

from quadilc._dispatch import implements
from quadilc._validate import nonnegative, positive, vector
from quadilc.disturbances.base import as_seed, make_rng
from quadilc.plant.rotations import body_rates, euler_rates

# ---- latency


@dataclass(frozen=True)
class Latency:
    """Sensor-to-actuator delay and its jitter.

    Attributes:
        delay: s, ≥ 0.
        jitter: s, ≥ 0; each period's delay is ``delay + U(0, jitter)``.
        seed: of the jitter's generator (``default_rng([seed, trial])``).
    """

    delay: float = 0.0
    jitter: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        nonnegative("delay", self.delay)
        nonnegative("jitter", self.jitter)
        object.__setattr__(self, "seed", as_seed("seed", self.seed))

    def effective_steps(self, steps: int, substeps: int, control_period: float,
                        trial: int) -> np.ndarray:
        """(N,) int64: the plant step from which each period's command acts (monotone)."""
        dt = control_period / substeps
        delay = np.full(steps, self.delay)
        if self.jitter > 0.0:
            delay = delay + make_rng(self.seed, trial, False).uniform(0.0, self.jitter, steps)
        start = np.arange(steps) * substeps + np.rint(delay / dt).astype(np.int64)
        return np.maximum.accumulate(start)


class Commands(NamedTuple):
    """The commands issued but not yet acting: a FIFO the loop keeps (kernel side).

    Attributes:
        queue: (Q, 4) commands; ``at``: (Q,) int64 plant step from which each acts;
        cursor: (2,) int64 [head, count]; ``active``: (4,) the command acting now.
    """

    queue: np.ndarray
    at: np.ndarray
    cursor: np.ndarray
    active: np.ndarray


def new_commands(capacity: int, active: np.ndarray) -> Commands:
    """An empty FIFO for ``capacity`` pending commands, ``active`` acting."""
    return Commands(np.zeros((capacity, 4)), np.zeros(capacity, dtype=np.int64),
                    np.zeros(2, dtype=np.int64), np.array(active, dtype=float))


@numba.njit(cache=True)
def push_command(cmd, u, at):  # type: ignore[no-untyped-def]
    """Queue ``u`` to act from plant step ``at``."""
    q = cmd.queue.shape[0]
    head, count = cmd.cursor[0], cmd.cursor[1]
    if count == q:  # the oldest can never act again once a later one is due: drop it
        head = (head + 1) % q
        count -= 1
    tail = (head + count) % q
    for i in range(4):
        cmd.queue[tail, i] = u[i]
    cmd.at[tail] = at
    cmd.cursor[0], cmd.cursor[1] = head, count + 1


@numba.njit(cache=True)
def next_switch(cmd, step):  # type: ignore[no-untyped-def]
    """Make every command due at or before plant step ``step`` active; the next due step
    (or a very large number when none is pending)."""
    q = cmd.queue.shape[0]
    while cmd.cursor[1] > 0 and cmd.at[cmd.cursor[0]] <= step:
        h = cmd.cursor[0]
        for i in range(4):
            cmd.active[i] = cmd.queue[h, i]
        cmd.cursor[0] = (h + 1) % q
        cmd.cursor[1] -= 1
    if cmd.cursor[1] > 0:
        return cmd.at[cmd.cursor[0]]
    return 1 << 62


# ---- measurement chain


def measure(sensor, k, true12, state, out):  # type: ignore[no-untyped-def]
    """The controller's 12-state at period ``k`` from the true 12-state into ``out``.

    ``state`` is the chain's own state (an estimator's estimate). Dispatched on the type of
    ``sensor``; compiled code only.
    """
    raise NotImplementedError


class DirectSensor(NamedTuple):
    """The true 12-state plus white noise (N, 12)."""

    noise: np.ndarray


@implements(measure, DirectSensor)
def _direct(sensor, k, true12, state, out):  # type: ignore[no-untyped-def]
    for i in range(12):
        out[i] = true12[i] + sensor.noise[k, i]


@dataclass(frozen=True)
class StateEstimator:
    """Noisy sensors and the filters that turn them into the controller's 12-state.

    Attributes:
        position_noise: σ of each position measurement, m.
        attitude_noise: σ of each Euler-angle measurement, rad.
        gyro_noise: σ of each body-rate sample, rad/s.
        gyro_bias: constant body-rate bias (3,), rad/s (not estimated: it shows in the rates
            and leaves each angle ``(1 − K) T b / K`` ahead, K the attitude gain).
        accel_noise: σ of the accelerometer, m/s² (on the period's mean acceleration).
        seed: of the sensors' generator (``default_rng([seed, trial])``).
    """

    position_noise: float = 0.005
    attitude_noise: float = 0.005
    gyro_noise: float = 0.01
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_noise: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position_noise", "attitude_noise", "gyro_noise", "accel_noise"):
            positive(name, getattr(self, name))
        object.__setattr__(self, "gyro_bias",
                           tuple(vector("gyro_bias", self.gyro_bias, 3).tolist()))
        object.__setattr__(self, "seed", as_seed("seed", self.seed))

    def gains(self, control_period: float) -> tuple[np.ndarray, float]:
        """Steady-state Kalman gains: position/velocity (2,) and attitude (scalar)."""
        t = control_period
        a = np.array([[1.0, t], [0.0, 1.0]])
        g = np.array([[0.5 * t * t], [t]])
        q = g @ g.T * self.accel_noise ** 2
        c = np.array([[1.0, 0.0]])
        r = np.array([[self.position_noise ** 2]])
        p = solve_discrete_are(a.T, c.T, q, r)
        pos_gain = (p @ c.T / (c @ p @ c.T + r)).ravel()
        # attitude: a random walk driven by the gyro noise over a period
        qa = (self.gyro_noise * t) ** 2
        ra = self.attitude_noise ** 2
        pa = 0.5 * (qa + math.sqrt(qa * qa + 4.0 * qa * ra))  # prior variance, steady state
        return pos_gain, pa / (pa + ra)

    def realize(self, steps: int, control_period: float, trial: int) -> EstimatorData:
        """The trial's sensor noise and the filter gains as the loop reads them."""
        rng = make_rng(self.seed, trial, False)
        noise = rng.standard_normal((steps, 12))
        noise[:, 0:3] *= self.position_noise
        noise[:, 3:6] *= self.attitude_noise
        noise[:, 6:9] *= self.accel_noise
        noise[:, 9:12] *= self.gyro_noise
        noise[:, 9:12] += np.asarray(self.gyro_bias)
        pos_gain, att_gain = self.gains(control_period)
        return EstimatorData(noise, float(pos_gain[0]), float(pos_gain[1]), att_gain,
                             control_period)


class EstimatorData(NamedTuple):
    """Kernel bundle of :class:`StateEstimator` for one trial.

    Attributes:
        noise: (N, 12) per period: position (3), attitude (3), accelerometer (3) and gyro
            (3, with the bias) errors.
        position_gain, velocity_gain: the position axes' Kalman gains.
        attitude_gain: the angles' complementary-filter gain.
        period: control period, s.
    """

    noise: np.ndarray
    position_gain: float
    velocity_gain: float
    attitude_gain: float
    period: float


#: Estimator state: the estimate (12), the true velocity at the last sample (3), started (1).
ESTIMATOR_STATE = 16


@implements(measure, EstimatorData)
def _estimated(sensor, k, true12, state, out):  # type: ignore[no-untyped-def]
    est = state[0:12]
    n = sensor.noise[k]
    t = sensor.period
    body = np.empty(3)
    body_rates(true12[3], true12[4], true12[9:12], body)
    gyro = np.empty(3)
    for i in range(3):
        gyro[i] = body[i] + n[9 + i]
    if state[15] == 0.0:
        # the vehicle was already flying: the filter has converged to the initial state
        for i in range(12):
            est[i] = true12[i]
        for i in range(3):
            state[12 + i] = true12[6 + i]
        state[15] = 1.0
    else:
        for i in range(3):
            acc = (true12[6 + i] - state[12 + i]) / t + n[6 + i]
            state[12 + i] = true12[6 + i]
            p_pred = est[i] + t * est[6 + i] + 0.5 * t * t * acc
            v_pred = est[6 + i] + t * acc
            innovation = true12[i] + n[i] - p_pred
            est[i] = p_pred + sensor.position_gain * innovation
            est[6 + i] = v_pred + sensor.velocity_gain * innovation
        rates = np.empty(3)
        euler_rates(est[3], est[4], gyro[0], gyro[1], gyro[2], rates)
        for i in range(3):
            pred = est[3 + i] + t * rates[i]
            err = true12[3 + i] + n[3 + i] - pred
            err = (err + math.pi) % (2.0 * math.pi) - math.pi
            est[3 + i] = pred + sensor.attitude_gain * err
    rates = np.empty(3)
    euler_rates(est[3], est[4], gyro[0], gyro[1], gyro[2], rates)
    for i in range(3):
        est[9 + i] = rates[i]
    for i in range(12):
        out[i] = est[i]


# ---- trials that do not repeat exactly


@dataclass(frozen=True)
class TrialVariation:
    """How one trial differs from the next on a real vehicle.

    Attributes:
        initial_scatter: σ of the initial 12-state's deviation from its nominal value, a
            scalar or 12 values in the state's units (m, rad, m/s, rad/s).
        start_offset: the disturbance's clock runs ``U(−start_offset, start_offset)`` s
            ahead of the trial's (a repeating disturbance not synchronized with the trial), s.
        thrust_drift: relative change of every rotor's thrust per trial (−0.01: 1 % less
            each trial, a sagging battery); trial j delivers ``(1 + thrust_drift)^j``.
        seed: of the generator (``default_rng([seed, trial])``).
    """

    initial_scatter: float | tuple[float, ...] = 0.0
    start_offset: float = 0.0
    thrust_drift: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        scatter = vector("initial_scatter", self.initial_scatter, 12)
        if np.any(scatter < 0):
            raise ValueError(f"initial_scatter: must be >= 0, got {scatter.tolist()}")
        object.__setattr__(self, "initial_scatter", tuple(scatter.tolist()))
        nonnegative("start_offset", self.start_offset)
        d = float(self.thrust_drift)
        if not math.isfinite(d) or d <= -1.0 or d >= 1.0:
            raise ValueError(f"thrust_drift: must be in (-1, 1), got {self.thrust_drift!r}")
        object.__setattr__(self, "seed", as_seed("seed", self.seed))

    def realize(self, trial: int) -> tuple[np.ndarray, float, float]:
        """Trial ``trial``'s initial-state deviation (12,), clock offset (s), thrust scale."""
        rng = make_rng(self.seed, trial, False)
        deviation = rng.standard_normal(12) * np.asarray(self.initial_scatter)
        offset = float(rng.uniform(-self.start_offset, self.start_offset))
        return deviation, offset, (1.0 + self.thrust_drift) ** trial
