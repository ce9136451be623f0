"""Step and gust responses flown on the nonlinear plant, and per-trial statistics.

Every response is a real trial (:func:`~quadilc.sim.runner.run_trial`) of the controller's
feedback law on the scenario's vehicle: the same compiled period, rotor limits and lag as any
experiment. The figures (docs/review-figures.md):

- :class:`TrialStatistics` of any :class:`~quadilc.sim.result.TrialResult`: peak and RMS
  error, control effort against the hover input, saturation and MPC-slack fractions;
- :class:`StepResponse`: a set-point step of the position (rise time 10–90 %, overshoot,
  2 % settling time);
- :class:`GustResponse`: hover under a :class:`~quadilc.sim.faults.GustBurst` (peak
  deviation, time to recover within a band).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from quadilc._validate import finite, positive, vector
from quadilc.analysis.loops import rebuild, setpoint_controller
from quadilc.control.controllers import FeedbackController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover, Step
from quadilc.sim.faults import GustBurst
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import Scenario, run_trial

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class TrialStatistics:
    """What a reviewer reads off one trial besides its RMSE.

    Attributes:
        status: how the trial ended (``"completed"`` or the reason it stopped).
        duration: flown time, s.
        peak_error: max over the flown instants of the 3-D position error, m.
        rms_error: RMS of the 3-D position error, m.
        effort_rms: RMS over the periods of |u_i − u_hover,i| per channel (u1 thrust N, u2 u3
            N, u4 N·m), u the commanded input, u_hover = [m g, 0, 0, 0] of the vehicle.
        effort_peak: the largest |u_i − u_hover,i| per channel, same units.
        steps: control periods the controller computed.
        saturated_steps: periods whose command was cut to fit the rotor limits.
        saturation_fraction: saturated_steps / steps.
        slack_steps: periods at which an MPC's QP needed its soft-constraint slack.
        slack_fraction: slack_steps / steps.
        qp_failures: QPs reported unsolved (the documented fallback was used).
    """

    status: str
    duration: float
    peak_error: float
    rms_error: float
    effort_rms: tuple[float, float, float, float]
    effort_peak: tuple[float, float, float, float]
    steps: int
    saturated_steps: int
    saturation_fraction: float | None
    slack_steps: int
    slack_fraction: float | None
    qp_failures: int


def trial_statistics(trial: TrialResult, vehicle: Any) -> TrialStatistics:
    """The :class:`TrialStatistics` of ``trial`` flown on ``vehicle`` (its hover input
    ``[m g, 0, 0, 0]``; any plant's parameters with ``mass`` and ``gravity``)."""
    err = np.linalg.norm(trial.position_error, axis=1)
    hover = np.array([vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0])
    dev = np.abs(np.asarray(trial.inputs, dtype=float) - hover)
    if not (np.all(np.isfinite(err)) and np.all(np.isfinite(dev))):
        raise ValueError(f"trial: trial {trial.trial} holds non-finite states or inputs")
    if dev.shape[0]:
        rms = np.sqrt(np.mean(dev ** 2, axis=0))
        peak = np.max(dev, axis=0)
    else:
        rms = peak = np.zeros(4)
    diag = trial.diagnostics
    steps = int(diag.steps)
    return TrialStatistics(
        status=str(trial.status), duration=float(trial.times[-1] - trial.times[0]),
        peak_error=float(np.max(err)), rms_error=float(np.sqrt(np.mean(err ** 2))),
        effort_rms=_four(rms), effort_peak=_four(peak), steps=steps,
        saturated_steps=int(diag.saturated_steps),
        saturation_fraction=diag.saturated_steps / steps if steps else None,
        slack_steps=int(diag.slack_steps),
        slack_fraction=diag.slack_steps / steps if steps else None,
        qp_failures=int(diag.qp_failures))


def _four(a: np.ndarray) -> tuple[float, float, float, float]:
    return float(a[0]), float(a[1]), float(a[2]), float(a[3])


# ---- step response

@dataclass(frozen=True)
class StepMetrics:
    """Classical step-response figures of one output (times from the step, s).

    Attributes:
        rise_time: from the first instant at ≥ 10 % of the step to the first at ≥ 90 %
            (linearly interpolated between samples), s; None if 90 % is never reached.
        overshoot: (max response − step) / step, %; 0 if it never passes the step.
        settling_time: when the response last enters the band ±band·|step| around the
            commanded final value, s after the step (interpolated between samples); None if
            it is still outside at the end of the flight.
        peak_time: when the response peaks, s after the step.
    """

    rise_time: float | None
    overshoot: float
    settling_time: float | None
    peak_time: float


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First time ``y`` reaches ``level`` (rising), linearly interpolated."""
    above = np.nonzero(y >= level)[0]
    if not above.size:
        return None
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1]))


def step_metrics(times: np.ndarray, response: np.ndarray, size: float,
                 band: float = 0.02) -> StepMetrics:
    """Rise, overshoot and settling of ``response`` (K,) to a step of ``size`` at times[0].

    ``response`` is the output's change since the step (same units as ``size``, which may be
    negative); ``band`` the settling band as a fraction of |size|.
    """
    a = finite("size", size)
    if a == 0.0:
        raise ValueError("size: the step must be non-zero")
    t = np.asarray(times, dtype=float) - float(times[0])
    y = np.asarray(response, dtype=float) / a  # normalized: the step goes 0 → 1
    if not np.all(np.isfinite(y)):
        raise ValueError("response: not finite")
    t10, t90 = _crossing(t, y, 0.1), _crossing(t, y, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    i_peak = int(np.argmax(y))
    overshoot = max(0.0, float(y[i_peak]) - 1.0) * 100.0
    outside = np.nonzero(np.abs(y - 1.0) > positive("band", band))[0]
    settle: float | None
    if not outside.size:
        settle = 0.0
    elif outside[-1] == y.size - 1:
        settle = None
    else:
        i = int(outside[-1])
        # interpolate where |y − 1| re-enters the band between samples i and i + 1
        e0, e1 = abs(y[i] - 1.0), abs(y[i + 1] - 1.0)
        frac = (e0 - band) / (e0 - e1) if e0 != e1 else 1.0
        settle = float(t[i] + frac * (t[i + 1] - t[i]))
    return StepMetrics(rise, overshoot, settle, float(t[i_peak]))


@dataclass(frozen=True)
class StepResponse:
    """A set-point step of the position flown on the vehicle (a trial that ended early
    shows so in ``statistics.status``; its metrics cover what was flown).

    Attributes:
        axis: "x", "y" or "z"; size: the step, m; at: when it is commanded, s.
        metrics: rise, overshoot, settling of that axis.
        cross_axis_peak: the largest deviation of the two other axes, m (coupling).
        statistics: of the whole trial.
        trial: the flown trial itself (not exported).
    """

    axis: str
    size: float
    at: float
    metrics: StepMetrics
    cross_axis_peak: float
    statistics: TrialStatistics
    trial: TrialResult = field(repr=False, compare=False)


@dataclass(frozen=True)
class ResponseSettings:
    """The flown responses.

    Attributes:
        hover: hover point (x, y, z), m, yaw 0.
        step_size: the set-point step, m; step_at: when, s; step_flight: trial length, s.
        settling_band: fraction of the step for the settling time.
        gust_force: the gust burst, N, world frame (enters like the disturbance d, as
            −force/m); gust_at: start, s; gust_length: s; gust_flight: trial length, s.
        recovery_band: the deviation within which the vehicle counts as recovered, m.
    """

    hover: tuple[float, float, float] = (0.0, 0.0, 1.0)
    step_size: float = 0.5
    step_at: float = 1.0
    step_flight: float = 15.0
    settling_band: float = 0.02
    gust_force: tuple[float, float, float] = (1.0, 0.0, 0.0)
    gust_at: float = 1.0
    gust_length: float = 0.5
    gust_flight: float = 15.0
    recovery_band: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "hover", tuple(vector("hover", self.hover, 3).tolist()))
        object.__setattr__(self, "gust_force",
                           tuple(vector("gust_force", self.gust_force, 3).tolist()))
        if finite("step_size", self.step_size) == 0.0:
            raise ValueError("step_size: must be non-zero")
        for name in ("step_at", "gust_at", "settling_band", "gust_length", "recovery_band"):
            positive(name, getattr(self, name))
        if positive("step_flight", self.step_flight) <= self.step_at:
            raise ValueError(f"step_flight: {self.step_flight} s ends before the step at "
                             f"{self.step_at} s")
        if positive("gust_flight", self.gust_flight) <= self.gust_at + self.gust_length:
            raise ValueError(f"gust_flight: {self.gust_flight} s ends before the gust does")


def _grid(duration: float, control_period: float, substeps: int, what: str) -> TimeGrid:
    steps = round(duration / control_period)
    try:
        return TimeGrid(steps * control_period, control_period, substeps)
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None


def fly_step(feedback: FeedbackController, vehicle: QuadrotorParams, axis: str,
             settings: ResponseSettings, substeps: int = 10) -> StepResponse:
    """Hover, then a set-point step of ``settings.step_size`` m along ``axis`` at
    ``settings.step_at`` s (on the control grid), flown with ``feedback``'s law."""
    if axis not in AXES:
        raise ValueError(f"axis: expected one of {', '.join(AXES)}, got {axis!r}")
    i = AXES.index(axis)
    T = feedback.control_period
    grid = _grid(settings.step_flight, T, substeps, "step_flight")
    k_step = round(settings.step_at / T)
    p0 = np.array(settings.hover)
    p1 = p0.copy()
    p1[i] += settings.step_size
    # one control period of transition: the controller samples a step
    ref = Step(p0=tuple(p0), p1=tuple(p1), t_step=k_step * T, duration=T)
    ctl = setpoint_controller(feedback, ref, grid.duration)
    trial = run_trial(Scenario(params=vehicle, reference=ref, grid=grid), ctl)
    stats = trial_statistics(trial, vehicle)
    after = slice(k_step, None)
    change = trial.states[after, i] - p0[i]
    metrics = step_metrics(trial.times[after], change, settings.step_size,
                           settings.settling_band)
    if not trial.status.ok:
        metrics = replace(metrics, settling_time=None)
    others = [j for j in range(3) if j != i]
    cross = float(np.max(np.abs(trial.states[:, others] - p0[others])))
    return StepResponse(axis, settings.step_size, k_step * T, metrics, cross, stats, trial)


# ---- gust response

@dataclass(frozen=True)
class GustResponse:
    """Hover under a gust burst.

    Attributes:
        force: the burst, N (world frame); at: its start, s; length: s.
        peak_deviation: the largest 3-D distance from the hover point after the burst
            starts, m; peak_time: when, s after the burst starts.
        recovery_time: from the end of the burst until the deviation stays within the band,
            s (0 if it never left it after the burst); None if not recovered by the end of
            the flight (or the trial ended early, ``statistics.status``).
        band: the recovery band, m.
        statistics: of the whole trial.
        trial: the flown trial itself (not exported).
    """

    force: tuple[float, float, float]
    at: float
    length: float
    peak_deviation: float
    peak_time: float
    recovery_time: float | None
    band: float
    statistics: TrialStatistics
    trial: TrialResult = field(repr=False, compare=False)


def fly_gust(feedback: FeedbackController, vehicle: QuadrotorParams,
             settings: ResponseSettings, substeps: int = 10) -> GustResponse:
    """Hover at ``settings.hover`` under a :class:`GustBurst` of ``settings.gust_force``."""
    T = feedback.control_period
    grid = _grid(settings.gust_flight, T, substeps, "gust_flight")
    ref = Hover(point=settings.hover)
    start, end = settings.gust_at, settings.gust_at + settings.gust_length
    gust = GustBurst(start=start, end=end, force=settings.gust_force)
    ctl = rebuild(feedback, ref, grid.duration)
    trial = run_trial(Scenario(params=vehicle, reference=ref, grid=grid, faults=(gust,)), ctl)
    stats = trial_statistics(trial, vehicle)
    t = trial.times
    dev = np.linalg.norm(trial.position_error, axis=1)
    during = t >= start
    i_peak = int(np.argmax(np.where(during, dev, -math.inf)))
    band = settings.recovery_band
    after = np.nonzero(t >= end)[0]
    outside = after[dev[after] > band]
    recovery: float | None
    if not trial.status.ok:
        recovery = None
    elif not outside.size:
        recovery = 0.0
    elif outside[-1] == t.size - 1:
        recovery = None
    else:
        i = int(outside[-1])
        frac = (dev[i] - band) / (dev[i] - dev[i + 1])
        recovery = float(t[i] + frac * (t[i + 1] - t[i]) - end)
    return GustResponse(settings.gust_force, start, settings.gust_length,
                        float(dev[i_peak]), float(t[i_peak] - start), recovery, band, stats,
                        trial)
