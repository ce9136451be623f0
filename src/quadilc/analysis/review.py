"""The reviewer's figures of every controller of a scenario: compute, tabulate, write.

:func:`review` takes a scenario (its vehicle, control period and plant steps) and the built
controllers; :func:`review_config` takes an experiment configuration and the registry's
``make_controller`` (passed in: this package imports nothing from ``experiments``). Per
controller the result holds the linearized loops at hover (margins at each input channel,
closed-loop bandwidths), the set-point steps, the gust response and, when given, the
statistics of the experiment's own trials. A learning controller is reviewed through its
feedback part (the loop that flies within a trial); laws shared by several controllers are
analysed once. :func:`format_review` prints the tables, :func:`write_review` writes
``review.json`` and ``review.txt`` (docs/review-figures.md defines every figure).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from quadilc.analysis.loops import (
    CHANNELS,
    LoopAnalysis,
    LoopSettings,
    analyze_loops,
    check_commands_plant,
)
from quadilc.analysis.responses import (
    GustResponse,
    ResponseSettings,
    StepResponse,
    TrialStatistics,
    fly_gust,
    fly_step,
    trial_statistics,
)
from quadilc.control.controllers import FeedbackController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import Scenario


@dataclass(frozen=True)
class ReviewSettings:
    """What is flown and how the loops are linearized.

    Attributes:
        loops: the hover, settling flight and frequency grid.
        responses: the set-point steps and the gust.
        step_axes: the axes stepped, each a separate flight.
    """

    loops: LoopSettings = field(default_factory=LoopSettings)
    responses: ResponseSettings = field(default_factory=ResponseSettings)
    step_axes: tuple[str, ...] = ("x", "z")

    def __post_init__(self) -> None:
        for axis in self.step_axes:
            if axis not in ("x", "y", "z"):
                raise ValueError(f"step_axes: expected 'x', 'y' or 'z', got {axis!r}")


@dataclass(frozen=True)
class FeedbackFigures:
    """The figures of one feedback law on the vehicle.

    Attributes:
        feedback: the law's name.
        loops: the linearized loops at hover (margins, bandwidths).
        steps: one set-point step per axis of ``ReviewSettings.step_axes``.
        gust: the gust response.
    """

    feedback: str
    loops: LoopAnalysis
    steps: tuple[StepResponse, ...]
    gust: GustResponse


@dataclass(frozen=True)
class ControllerReview:
    """One controller of the scenario.

    Attributes:
        name: the controller's name.
        feedback: the name of the feedback law reviewed (its own for a feedback controller,
            the one it wraps for a learning controller).
        learning: whether ``name`` is a learning controller (then the figures are its
            feedback part's: the loop that flies within a trial, before any feedforward).
        model: the controller's model of the vehicle.
        figures: see :class:`FeedbackFigures`.
        trials: statistics of the experiment's own trials of this controller (empty when
            none were given).
    """

    name: str
    feedback: str
    learning: bool
    model: QuadrotorParams
    figures: FeedbackFigures
    trials: tuple[TrialStatistics, ...] = ()

    @property
    def delay_margin(self) -> float | None:
        """The smallest delay margin over the four input channels, s (None: unlimited)."""
        dms = [c.margins.delay_margin for c in self.figures.loops.channels
               if c.margins.delay_margin is not None]
        return min(dms, default=None)


@dataclass(frozen=True)
class Review:
    """Every controller's figures on one vehicle.

    Attributes:
        vehicle: the true plant flown (its parameters: QuadrotorParams or another
            registered plant's).
        control_period: s; plant_substeps: RK4 steps per control period.
        latency: the scenario's worst sensor-to-actuator delay (delay + jitter), s; it is not
            in the linear models or the flights, and is compared with the delay margins.
        notes: what the figures leave out of the scenario (latency, estimator, noise, faults,
            disturbance).
        controllers: one per controller, in the order given.
        settings: how the figures were made.
    """

    vehicle: Any
    control_period: float
    plant_substeps: int
    latency: float
    notes: tuple[str, ...]
    controllers: tuple[ControllerReview, ...]
    settings: ReviewSettings


def feedback_part(controller: Any) -> FeedbackController:
    """The compiled feedback law a controller flies within a trial, or a one-line error."""
    fb = getattr(controller, "feedback", controller)
    if not isinstance(fb, FeedbackController):
        name = getattr(controller, "name", type(controller).__name__)
        raise ValueError(f"controllers: {name!r} has no compiled feedback law; the review "
                         "linearizes and flies compiled feedback controllers only")
    check_commands_plant(fb)
    return fb


def _notes(scenario: Scenario) -> tuple[str, ...]:
    notes = ["figures are of the feedback law on the true vehicle with the exact state "
             "measured, no disturbance"]
    if scenario.latency is not None and scenario.latency.delay + scenario.latency.jitter > 0:
        notes.append("the scenario's latency is not in the linear models or the flights; "
                     "compare it with the delay margins")
    if scenario.estimator is not None:
        notes.append("the scenario's state estimator is not in the linear models or the "
                     "flights")
    if scenario.noise is not None:
        notes.append("the scenario's measurement noise is left out")
    if scenario.faults:
        notes.append("the scenario's faults are left out")
    if getattr(scenario, "autopilot", None) is not None:
        notes.append("the scenario's autopilot inner loop is left out: the controllers' "
                     "thrust and moments drive the vehicle directly")
    return tuple(notes)


def review(scenario: Scenario, controllers: Sequence[Any],
           settings: ReviewSettings | None = None,
           trials: Mapping[str, Any] | None = None) -> Review:
    """The figures of every controller in ``controllers`` on ``scenario``'s vehicle.

    ``controllers`` are built controllers (feedback or learning, any reference); ``trials``
    optionally maps a controller's name to its experiment trials (a sequence of
    :class:`~quadilc.sim.result.TrialResult`, or an object with ``.trials``, e.g. an
    experiment's ``ControllerRun``) whose statistics are added.
    """
    s = settings if settings is not None else ReviewSettings()
    if not controllers:
        raise ValueError("controllers: nothing to review")
    vehicle = scenario.params
    grid = scenario.grid
    substeps = grid.plant_substeps
    done: dict[Any, FeedbackFigures] = {}
    out = []
    for ctl in controllers:
        fb = feedback_part(ctl)
        if abs(fb.control_period - grid.control_period) > 1e-12 * grid.control_period:
            raise ValueError(f"controllers: {ctl.name!r} runs at {fb.control_period} s, the "
                             f"scenario at {grid.control_period} s")
        key = (fb.name, fb.settings, fb.model)
        if key not in done:
            loops = analyze_loops(fb, vehicle, substeps, s.loops)
            steps = tuple(fly_step(fb, vehicle, axis, s.responses, substeps)
                          for axis in s.step_axes)
            gust = fly_gust(fb, vehicle, s.responses, substeps)
            done[key] = FeedbackFigures(fb.name, loops, steps, gust)
        flown: tuple[TrialStatistics, ...] = ()
        if trials is not None and ctl.name in trials:
            runs = trials[ctl.name]
            runs = getattr(runs, "trials", runs)
            flown = tuple(trial_statistics(t, vehicle) for t in runs
                          if isinstance(t, TrialResult))
        out.append(ControllerReview(ctl.name, fb.name, fb is not ctl, fb.model, done[key],
                                    flown))
    latency = 0.0 if scenario.latency is None else (scenario.latency.delay
                                                    + scenario.latency.jitter)
    return Review(vehicle, grid.control_period, substeps, latency, _notes(scenario),
                  tuple(out), s)


class ConfigLike(Protocol):
    """What :func:`review_config` reads of an experiment configuration."""

    @property
    def scenario(self) -> Scenario: ...

    @property
    def model(self) -> QuadrotorParams: ...

    @property
    def controllers(self) -> tuple[str, ...]: ...


def review_config(config: ConfigLike,
                  make_controller: Callable[[str, Reference, QuadrotorParams, float, float],
                                            Any],
                  settings: ReviewSettings | None = None,
                  trials: Mapping[str, Any] | None = None) -> Review:
    """:func:`review` of every controller a configuration names.

    ``make_controller(name, reference, model, control_period, duration)`` builds one (the
    registry's :func:`quadilc.experiments.registry.make_controller`).
    """
    sc = config.scenario
    ctls = [make_controller(name, sc.reference, config.model, sc.grid.control_period,
                            sc.grid.duration) for name in config.controllers]
    return review(sc, ctls, settings, trials)


# ---- plain data, text and files

def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.metadata.get("export", True) and f.repr}
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float | np.floating):
        v = float(value)
        # JSON has no infinities: an absent rotor limit is written as the string
        return v if math.isfinite(v) else str(v)
    if isinstance(value, np.integer):
        return int(value)
    return str(value)


def review_to_dict(result: Review) -> dict[str, Any]:
    """The review as plain JSON-ready data (the linear models themselves left out)."""
    data: dict[str, Any] = _plain(result)
    data["channels"] = list(CHANNELS)
    for entry, ctl in zip(data["controllers"], result.controllers, strict=True):
        entry["delay_margin"] = ctl.delay_margin
        entry["delay_margin_left"] = (None if ctl.delay_margin is None
                                      else ctl.delay_margin - result.latency)
        entry["stable"] = ctl.figures.loops.stable
    return data


def _f(value: float | None, spec: str = ".3g") -> str:
    return "-" if value is None else format(value, spec)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line, "-" * len(line)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return out


def _label(c: ControllerReview) -> str:
    return f"{c.name} [{c.feedback}]" if c.learning else c.name


def _same_as(result: Review) -> dict[str, str]:
    """Controllers whose figures an earlier controller of the review already shows."""
    first: dict[int, str] = {}
    same = {}
    for c in result.controllers:
        key = id(c.figures)
        if key in first:
            same[c.name] = first[key]
        else:
            first[key] = c.name
    return same


def _see(c: ControllerReview, same: dict[str, str], columns: int) -> list[str]:
    return [_label(c), f"= {same[c.name]}", *[""] * (columns - 2)]


def format_review(result: Review) -> str:
    """The review as plain-text tables (units in the headers; '-': none, see the docs)."""
    v = result.vehicle
    s = result.settings
    ratio = 4 * float(v.max_rotor_thrust) / (v.mass * v.gravity)
    lag = getattr(v, "motor_time_constant", None)
    lines = [f"Review on the vehicle {type(v).__name__}: m = {v.mass:g} kg, thrust-to-weight "
             f"{ratio:.3g}" + ("" if lag is None else f", rotor lag {lag:g} s")
             + f"; control period {result.control_period:g} s, {result.plant_substeps} "
             f"plant steps per period; latency {result.latency:g} s",
             *(f"note: {n}" for n in result.notes), "",
             f"Loops at hover {s.loops.hover} m, broken at one plant input with the other "
             "three closed"]
    rows = []
    same = _same_as(result)
    for c in result.controllers:
        la = c.figures.loops
        if c.name in same:
            rows.append(_see(c, same, 13))
            continue
        for ch in la.channels:
            m = ch.margins
            low, high = m.disk_gain_margin
            rows.append([_label(c), ch.channel, _f(m.crossover), _f(m.phase_margin, ".1f"),
                         _f(m.gain_margin, ".1f"), _f(m.gain_margin_low, ".1f"),
                         _f(m.delay_margin), _f(m.delay_margin_periods, ".1f"),
                         _f(m.disk_margin, ".2f"), f"{_f(low, '.1f')}/{_f(high, '.1f')}",
                         _f(m.disk_phase_margin, ".1f"), _f(m.sensitivity_peak, ".1f"),
                         f"{la.spectral_radius:.4f}" + ("" if la.stable else " UNSTABLE")])
    lines += _table(["controller", "channel", "wc rad/s", "PM deg", "GM dB", "GMlow dB",
                     "DM s", "DM T", "disk a", "disk GM dB", "disk PM deg", "|S|max dB",
                     "rho"], rows)
    lines += ["", "Closed-loop bandwidths at hover, -3 dB, rad/s (resonance peak dB)"]
    rows = []
    for c in result.controllers:
        la = c.figures.loops
        if c.name in same:
            rows.append(_see(c, same, 9))
            continue
        cells = [_label(c)]
        by_name = {b.output: b for b in (*la.position, *la.attitude) if b is not None}
        for out in ("x", "y", "z", "phi", "theta", "psi"):
            b = by_name.get(out)
            cells.append("-" if b is None else f"{_f(b.bandwidth)} ({b.peak:.1f})")
        if la.stable:
            cells.append(_f(c.delay_margin))
            cells.append(_f(None if c.delay_margin is None
                            else c.delay_margin - result.latency))
        else:
            cells += ["unstable", "unstable"]
        rows.append(cells)
    lines += _table(["controller", "x", "y", "z", "phi", "theta", "psi", "DM s",
                     "DM-latency s"], rows)
    r = s.responses
    lines += ["", f"Set-point steps of {r.step_size:g} m at {r.step_at:g} s "
              f"(settling band {r.settling_band:.0%})"]
    rows = []
    for c in result.controllers:
        if c.name in same:
            rows.append(_see(c, same, 15))
            continue
        for st in c.figures.steps:
            sm = st.metrics
            rows.append([_label(c), st.axis, _f(sm.rise_time), _f(sm.overshoot, ".1f"),
                         _f(sm.settling_time), _f(sm.peak_time), _f(st.cross_axis_peak),
                         *_stat_cells(st.statistics)])
    lines += _table(["controller", "axis", "rise s", "overshoot %", "settle s", "peak s",
                     "cross m", *_STAT_HEADER], rows)
    lines += ["", f"Gust of {list(r.gust_force)} N for {r.gust_length:g} s at "
              f"{r.gust_at:g} s (recovery within {r.recovery_band:g} m)"]
    rows = []
    for c in result.controllers:
        if c.name in same:
            rows.append(_see(c, same, 12))
            continue
        g = c.figures.gust
        rows.append([_label(c), _f(g.peak_deviation), _f(g.peak_time), _f(g.recovery_time),
                     *_stat_cells(g.statistics)])
    lines += _table(["controller", "peak dev m", "peak at s", "recover s", *_STAT_HEADER],
                    rows)
    rows = []
    for c in result.controllers:
        for j, t in enumerate(c.trials):
            rows.append([c.name, str(j + 1), *_stat_cells(t)])
    if rows:
        lines += ["", "The experiment's trials"]
        lines += _table(["controller", "trial", *_STAT_HEADER], rows)
    return "\n".join(lines) + "\n"


_STAT_HEADER = ["status", "peak err m", "rms err m", "effort rms u1..u4", "effort peak u1..u4",
                "sat %", "slack %", "qp fail"]


def _stat_cells(t: TrialStatistics) -> list[str]:
    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100 * x:.1f}"

    return [t.status if t.status == "completed" else t.status.split(":")[0],
            _f(t.peak_error), _f(t.rms_error), "/".join(f"{e:.2g}" for e in t.effort_rms),
            "/".join(f"{e:.2g}" for e in t.effort_peak), pct(t.saturation_fraction),
            pct(t.slack_fraction), str(t.qp_failures)]


def write_review(result: Review, directory: str | Path) -> tuple[Path, Path]:
    """Write ``review.json`` and ``review.txt`` into the existing ``directory``.

    Refuses (one-line ValueError) to replace either file if it exists, and writes neither
    then. Suitable as (part of) the ``extra`` hook of
    :func:`quadilc.report.store.write_results`, which writes into a fresh directory.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"directory: {d} is not a directory")
    paths = (d / "review.json", d / "review.txt")
    for p in paths:
        if p.exists():
            raise ValueError(f"directory: {p} exists; not overwriting it")
    with paths[0].open("x") as fh:
        json.dump(review_to_dict(result), fh, indent=1, allow_nan=False)
        fh.write("\n")
    with paths[1].open("x") as fh:
        fh.write(format_review(result))
    return paths
