"""The vehicle identified between trials from the recorded flight, by least squares.

A learning controller's lifted model (:mod:`quadilc.learning.lifted`) is the closed loop of
the feedback controller and a model of the plant. When the vehicle differs from the
controller's model (a lighter or heavier vehicle, another inertia, a sagging battery), a
model linearized about the controller's nominal parameters predicts the wrong effect of a
feedforward change, and learning over- or under-steps. Here the plant is identified from
what the controller recorded in the last trial: the measured states (N, 12) and the inputs
it commanded (N, 4), with the paper model's structure

    Δv / T = (1 / m) · mean(u1 r3) − g e3 + b                 (translation, 3 rows a sample)
    Δω_i / T = (1 / I_i) · (l u_{i+1} + gyroscopic term) + b_i   (roll and pitch)

where r3 is the body z axis in the world (from the Euler angles), T the control period and
b a constant per axis that absorbs the mean of every unmeasured disturbance.

Both sides are low-passed (zero phase) to the band in which the flight itself moves
(``cutoff``, 0.5 Hz: around the position loop's bandwidth) before the fit. Above it the data
are dominated by what the controller does not measure (a disturbance, gusts, sensor noise),
and since the feedback reacts to those, they correlate with its inputs: fitted over the
whole band, the paper preset's 1 Hz disturbance biased the mass by −3 % to +6 % (and the
fitted delay and lag ran to the edges of their grids); in the band, within 0.3 % on every
shipped scenario without noise and within 1.5 % with the realistic gust and noise.

The identified mass is the *effective* one: a thrust coefficient off by a factor s (a
battery that sags) is indistinguishable from a mass m / s, and that is what the loop needs.
Likewise the inertias are effective ones (the moments are thrust differences). The yaw
inertia is kept: yaw is barely excited by a flight and its moment (rotor drag) is bounded
tightly, so the data do not determine it (fits were off by a factor 2-3).

A deviation from the controller's model that is not larger than ``deadband`` or three
standard errors is not acted on, so a vehicle that matches its model keeps its model exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from quadilc._validate import nonnegative, positive
from quadilc.learning.filters import QFilter
from quadilc.plant.params import QuadrotorParams


@dataclass(frozen=True)
class IdentificationSettings:
    """How the vehicle is identified between trials.

    Attributes:
        cutoff: the fit's band, Hz (zero-phase low-pass of both sides).
        deadband: relative deviation of a parameter from the model below which the model's
            value is kept.
        bounds: the identified mass and inertias are clipped to these multiples of the
            model's (a fit far outside them means the data say little).
        inertia: identify the roll and pitch inertias too (else only the mass).
        edge: s ignored at each end of a trial (the filter's edge effects, the initial
            transient).
        feedback: give the feedback controller the identified mass and roll and pitch
            inertias as well (its inversions then command what the vehicle needs).
        hysteresis: the feedback's mass moves only when the identified one differs from it
            by more than this fraction (the fit's scatter does not rebuild it every trial).
        relearn: a change of the feedback's mass by more than this fraction changes the
            loop the feedforward was learned in: that trial is not learned from and the
            learning starts afresh on the new loop (smaller changes keep the loop: with
            the mass scaled as the thrust, the controller's commands reach the vehicle as
            accelerations unchanged, so the learned feedforward still holds).
        rehearsal: Gauss-Newton iterations of a norm-optimal law's step on the trial
            rehearsed offline on the identified vehicle (:mod:`quadilc.learning.rehearsal`;
            the law's own step size then scales the rehearsed optimum); 0: the law's step
            on the lifted model alone.
        follow_drift: without ``feedback``, the feedback's mass still follows the vehicle's
            change since the first trial learned from (a battery that sags), not its offset
            from the model (:meth:`~quadilc.learning.controller.LearningController.
            _follow_drift`).
        worthwhile: a rehearsed iteration must lower Σ‖e‖² by this fraction; a step
            predicted to gain less is not flown (below it the rehearsal's own error
            dominates: on a converged loop such steps made the next trial worse).
    """

    cutoff: float = 0.5
    deadband: float = 0.03
    bounds: tuple[float, float] = (0.5, 2.0)
    inertia: bool = False
    edge: float = 0.5
    feedback: bool = False
    hysteresis: float = 0.01
    relearn: float = 0.05
    rehearsal: int = 4
    worthwhile: float = 0.01
    follow_drift: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.rehearsal, int) or self.rehearsal < 0:
            raise ValueError(f"rehearsal: expected an integer >= 0, got {self.rehearsal!r}")
        positive("cutoff", self.cutoff)
        nonnegative("deadband", self.deadband)
        nonnegative("edge", self.edge)
        nonnegative("relearn", self.relearn)
        nonnegative("hysteresis", self.hysteresis)
        nonnegative("worthwhile", self.worthwhile)
        lo, hi = self.bounds
        if not 0.0 < positive("bounds", lo) < 1.0 < hi:
            raise ValueError(f"bounds: expected (lo, hi) with 0 < lo < 1 < hi, got {self.bounds}")


@dataclass(frozen=True)
class VehicleEstimate:
    """The vehicle as identified from one trial.

    Attributes:
        mass: effective mass, kg (the model's mass over the thrust scale).
        inertia: effective Ix, Iy, Iz, kg m² (3,).
        mass_std: standard error of 1 / mass relative to its value.
        residual: RMS residual of the translational fit, m/s².
        samples: samples used.
        fitted_mass: the fit's mass before the deadband and bounds, kg (its trend across
            trials says how the vehicle drifts; NaN: not known).
    """

    mass: float
    inertia: tuple[float, float, float]
    mass_std: float
    residual: float
    samples: int
    fitted_mass: float = math.nan

    def thrust_scale(self, model: QuadrotorParams) -> float:
        """What the vehicle delivers per commanded newton as the model sees it (m0 / m)."""
        return model.mass / self.mass

    def params(self, model: QuadrotorParams) -> QuadrotorParams:
        """``model`` with the identified mass and inertias (rotor limits, arm, g kept)."""
        ix, iy, iz = self.inertia
        return replace(model, mass=self.mass, Ix=ix, Iy=iy, Iz=iz)


def _body_z(angles: np.ndarray) -> np.ndarray:
    """The body z axis in the world for Z-Y-X Euler angles (N, 3) → (N, 3)."""
    phi, theta, psi = angles[:, 0], angles[:, 1], angles[:, 2]
    cphi, sphi = np.cos(phi), np.sin(phi)
    return np.stack([cphi * np.sin(theta) * np.cos(psi) + sphi * np.sin(psi),
                     cphi * np.sin(theta) * np.sin(psi) - sphi * np.cos(psi),
                     cphi * np.cos(theta)], axis=1)


def _fit(regressor: np.ndarray, target: np.ndarray, axes: int
         ) -> tuple[float, float, float]:
    """Least squares of ``target ≈ θ regressor + b_axis`` over samples × ``axes`` rows.

    ``regressor`` and ``target`` are (n, axes). Returns θ, its standard error and the RMS
    residual.
    """
    n = regressor.shape[0]
    cols = [regressor.reshape(-1)]
    for i in range(axes):
        e = np.zeros((n, axes))
        e[:, i] = 1.0
        cols.append(e.reshape(-1))
    x = np.stack(cols, axis=1)
    y = target.reshape(-1)
    sol, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ sol
    dof = max(1, y.size - x.shape[1])
    sigma2 = float(res @ res) / dof
    cov = sigma2 * np.linalg.pinv(x.T @ x)
    return float(sol[0]), float(math.sqrt(max(cov[0, 0], 0.0))), float(math.sqrt(sigma2))


def _accept(value: float, nominal: float, rel_std: float, s: IdentificationSettings) -> float:
    """The identified ``value`` if it differs from ``nominal`` clearly, else ``nominal``."""
    if not math.isfinite(value) or value <= 0.0:
        return nominal
    lo, hi = s.bounds
    value = min(max(value, lo * nominal), hi * nominal)
    dev = abs(value / nominal - 1.0)
    if dev <= s.deadband or dev <= 3.0 * rel_std:
        return nominal
    return value


def identify(states: np.ndarray, commands: np.ndarray, model: QuadrotorParams,
             control_period: float, settings: IdentificationSettings | None = None
             ) -> VehicleEstimate | None:
    """The vehicle's effective mass and inertias from one trial (None: too short to tell).

    Args:
        states: measured 12-state before each step, (N, 12) (paper ordering).
        commands: the paper inputs the controller commanded at each step, (N, 4)
            (u1 thrust, N; u2 = F4 − F2, u3 = F3 − F1, N; u4 yaw moment, N·m).
        model: the controller's model (the starting point and the fallback).
        control_period: T, s.
        settings: band and acceptance (default :class:`IdentificationSettings`).
    """
    s = settings or IdentificationSettings()
    dt = positive("control_period", control_period)
    states = np.asarray(states, dtype=float)
    commands = np.asarray(commands, dtype=float)
    n = min(states.shape[0], commands.shape[0])
    edge = int(round(s.edge / dt))
    if n - 1 - 2 * edge < 50 or not (np.all(np.isfinite(states[:n]))
                                     and np.all(np.isfinite(commands[:n]))):
        return None
    band = QFilter(s.cutoff)
    keep = slice(edge, n - 1 - edge)

    def lowpass(x: np.ndarray) -> np.ndarray:
        return band.apply(x, dt)[keep]

    vel, rate = states[:n, 6:9], states[:n, 9:12]
    acc = (vel[1:] - vel[:-1]) / dt                       # mean over period k, (n-1, 3)
    acc[:, 2] += model.gravity
    r3 = 0.5 * (_body_z(states[:n - 1, 3:6]) + _body_z(states[1:n, 3:6]))
    theta, se, res = _fit(lowpass(commands[:n - 1, :1] * r3), lowpass(acc), 3)
    rel = se / abs(theta) if theta != 0 else math.inf
    mass = _accept(1.0 / theta if theta > 0 else math.nan, model.mass, rel, s)
    inertia = [model.Ix, model.Iy, model.Iz]
    if s.inertia:
        alpha = (rate[1:] - rate[:-1]) / dt
        w = 0.5 * (rate[:-1] + rate[1:])
        torque = np.stack([
            model.arm_length * commands[:n - 1, 1] + (model.Iy - model.Iz) * w[:, 1] * w[:, 2],
            model.arm_length * commands[:n - 1, 2] + (model.Iz - model.Ix) * w[:, 0] * w[:, 2],
        ], axis=1)
        for i in range(2):
            reg = lowpass(torque[:, i:i + 1])
            if float(np.std(reg)) <= 0.0:
                continue
            th, se_i, _ = _fit(reg, lowpass(alpha[:, i:i + 1]), 1)
            rel_i = se_i / abs(th) if th != 0 else math.inf
            inertia[i] = _accept(1.0 / th if th > 0 else math.nan, inertia[i], rel_i, s)
    return VehicleEstimate(mass, (inertia[0], inertia[1], inertia[2]), rel, res,
                           keep.stop - keep.start, 1.0 / theta if theta > 0 else math.nan)


#: fitted masses a drift's trend is read from at most (the last ones), and at least (a line
#: through three leaves one degree of freedom to test its slope against)
DRIFT_WINDOW = 6
DRIFT_MIN = 3


@dataclass(frozen=True)
class DriftTrend:
    """A significant trend of the fitted mass across trials.

    Attributes:
        slope: the least-squares line's slope in the logarithm of the mass, per trial (a
            thrust that loses a fraction of itself every trial compounds: the effective
            mass grows geometrically, a line in its logarithm).
    """

    slope: float

    def change(self, start: float, end: float) -> float:
        """The relative change of the mass the line predicts from trial ``start`` to
        ``end`` (a factor on the mass at ``start``, −)."""
        return math.exp(self.slope * (end - start))


def drift_trend(fits: tuple[tuple[float, float], ...], within: float = 0.0
                ) -> DriftTrend | None:
    """The trend of the last ``DRIFT_WINDOW`` fitted masses, or None when it is not
    significant (fewer than ``DRIFT_MIN`` fits, or a slope within Student's t at 95 %
    of its standard error).

    Args:
        fits: (trial index, fitted mass kg) in the order fitted.
        within: the standard error of one fitted mass within its trial, kg (a floor on
            the scatter the slope is tested against, relative to the masses' mean).

    The line is fitted to the logarithm of the masses: a sag of a fixed fraction a trial
    is then a line, where a line in the mass itself lagged it more every trial. The slope
    is tested against the line's own residuals, not the fit's standard error within a
    trial: under gusts and noise (``realistic``) the fitted mass scatters ±2.5 % from trial
    to trial, about ten times that standard error, and a test on it read the scatter as
    drift. The t quantile is taken for the degrees of freedom the window
    leaves (12.7 with three fits, 2.78 with six), so a trend counts from the third fit on
    and the test's false-alarm rate stays at 5 % whatever the window.
    """
    from scipy.special import stdtrit  # Student's t quantile; scipy.stats costs 0.5 s

    if len(fits) < DRIFT_MIN:
        return None
    t, m = np.array(fits[-DRIFT_WINDOW:], dtype=float).T
    if not np.all(np.isfinite(m) & (m > 0)):
        return None
    y = np.log(m)
    slope, icpt = np.polyfit(t, y, 1)
    res = y - (slope * t + icpt)
    dof = t.size - 2
    spread = float(np.sum((t - t.mean()) ** 2))
    rel = within / float(np.mean(m))
    se = math.sqrt(max(float(res @ res) / dof, rel * rel) / spread)
    if abs(slope) <= float(stdtrit(dof, 0.975)) * se:
        return None
    return DriftTrend(float(slope))
