"""Figures of an experiment: pure functions of the trial logs, saved as PNG files.

Every figure is built by a function that returns a matplotlib ``Figure`` (or ``None`` when
it would have no data), so it can be inspected before it is saved; :func:`figures` gathers
them and :func:`plot_all` writes them. Every controller keeps one colour in every figure
(:mod:`quadilc.report.palette`, shared with the HTML page); every axis is labelled with its
unit; a panel appears only when it has something to show.

The functions read only ``result.runs``: a mapping from controller name to an object whose
``trials`` are the :class:`~quadilc.sim.result.TrialResult` logs of its trials, in order.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import LogFormatterSciNotation, MaxNLocator  # noqa: E402

from quadilc._processes import can_fork  # noqa: E402
from quadilc.report.palette import DESIRED_COLOR, FIRST_TRIAL_COLOR, controller_colors  # noqa: E402

if TYPE_CHECKING:
    from quadilc.sim.result import TrialResult


class _Run(Protocol):
    @property
    def trials(self) -> Sequence[TrialResult]: ...


class Result(Protocol):
    """What the figures need from an experiment: its trials per controller, in order."""

    @property
    def runs(self) -> Mapping[str, _Run]: ...


#: Resolution of the saved PNGs, dots per inch; with the figure sizes below, text is at
#: least 9 pt, readable at 100 % zoom.
DPI = 100
_STYLE: Any = {"font.size": 10, "axes.titlesize": 11, "legend.fontsize": 9,
          "axes.grid": True, "grid.alpha": 0.3}
_INPUT_LABELS = ("u1, thrust (N)", "u2 = F4 − F2 (N)", "u3 = F3 − F1 (N)",
                 "u4, yaw moment (N·m)")


def plot_all(result: Result, out: Path, workers: int | None = None) -> list[Path]:
    """Write every figure that has data into directory ``out``; returns their paths.

    Rendering, not building, is what takes the time (about half a second of CPU per figure),
    so the figures are rendered side by side on ``workers`` forked processes (None: one per
    CPU, at most one per figure; 1, or where fork is unavailable: in this process, one after
    the other). Every figure is the same, however it was rendered.
    """
    return start_figures(result, out, workers).wait()


class PendingFigures:
    """Figures being rendered by forked processes (:func:`start_figures`); :meth:`wait`
    for their paths. Use as a context manager so that an error stops the renderers."""

    def __init__(self, out: Path, names: list[str], pool: Any, pending: Any,
                 done: list[Path] | None = None):
        self.out, self.names, self._pool, self._pending = out, names, pool, pending
        self._done = done

    def wait(self) -> list[Path]:
        """The written figures' paths, in :data:`_BUILDERS` order, once all are written."""
        if self._done is None:
            try:
                saved = set(self._pending.get())
            finally:
                self.close()
            self._done = [self.out / name for name in self.names if name in saved]
        return self._done

    def close(self) -> None:
        """Stop any renderer still running (its figure is not written)."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> PendingFigures:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_figures(result: Result, out: Path, workers: int | None = None) -> PendingFigures:
    """Start writing every figure that has data into ``out``, in forked processes (see
    :func:`plot_all` for ``workers``), and return at once, so that the caller can write its
    other files meanwhile. With one worker, or without fork, they are written before it
    returns. ``result`` must not change until :meth:`PendingFigures.wait` returns."""
    names = list(_BUILDERS)
    out = Path(out)
    if workers is None:
        workers = min(len(names), os.cpu_count() or 1)
    if workers <= 1 or not can_fork():
        return PendingFigures(out, names, None, None,
                              [out / name for name in names if _render(result, out, name)])
    global _SHARED
    _SHARED = (result, out)  # read by the forked renderers, copied at the fork
    try:
        pool = multiprocessing.get_context("fork").Pool(min(workers, len(names)))
    finally:
        _SHARED = None
    # the slowest figure (the 3-D paths) first; chunks of one, so none waits behind another
    return PendingFigures(out, names, pool, pool.map_async(_render_shared, names, chunksize=1))


#: What forked renderers read (set for the duration of :func:`plot_all`).
_SHARED: tuple[Result, Path] | None = None


def _render_shared(name: str) -> str | None:
    assert _SHARED is not None
    return name if _render(*_SHARED, name) else None


def _render(result: Result, out: Path, name: str) -> bool:
    """Build, save and close figure ``name``; False when it has no data."""
    fig = _BUILDERS[name](result)
    if fig is None:
        return False
    fig.savefig(out / name, dpi=DPI)
    plt.close(fig)
    return True


def figures(result: Result) -> dict[str, Figure]:
    """Every figure of ``result`` that has data, by file name (not yet saved).

    ``path3d.png`` desired vs flown paths; ``error.png`` position error over time;
    ``convergence.png`` RMSE per trial; ``inputs.png`` commanded inputs of the last trial;
    ``learning.png`` per-trial learning figures. The caller owns the figures (close them).
    """
    out = {}
    for filename, build in _BUILDERS.items():
        fig = build(result)
        if fig is not None:
            out[filename] = fig
    return out


class _PlainLogFormatter(LogFormatterSciNotation):
    """Log-axis tick labels as plain numbers (0.05, not 5×10⁻²), on the ticks matplotlib's
    own formatter would label."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        return f"{x:g}" if super().__call__(x, pos) else ""


def _plain_log(ax: Axes) -> None:
    ax.yaxis.set_major_formatter(_PlainLogFormatter())
    ax.yaxis.set_minor_formatter(_PlainLogFormatter(labelOnlyBase=False))


def _colors(result: Result) -> dict[str, str]:
    return controller_colors(result.runs)


def _ended_early(t: TrialResult) -> str:
    """'' for a completed trial, else e.g. 'diverged at 12.3 s'."""
    if t.status.ok:
        return ""
    when = "" if t.status.time is None else f" at {t.status.time:.1f} s"
    return f"{t.status.kind.value}{when}"


def _outside_legend(fig: Figure, handles: list[Line2D], title: str | None = None) -> None:
    fig.legend(handles=handles, loc="outside right upper", title=title, frameon=False)


def _controller_handles(result: Result, note: Mapping[str, str] | None = None) -> list[Line2D]:
    colors = _colors(result)
    note = note or {}
    return [Line2D([], [], color=colors[n], lw=2,
                   label=n + (f"\n({note[n]})" if note.get(n) else "")) for n in result.runs]


def paths_figure(result: Result) -> Figure | None:
    """Desired path, trial 1 and the last trial in 3-D, one panel per controller (m)."""
    names = list(result.runs)
    if not names:
        return None
    colors = _colors(result)
    ncols = min(3, len(names))
    nrows = math.ceil(len(names) / ncols)
    with plt.rc_context(_STYLE):
        fig = plt.figure(figsize=(4.6 * ncols, 4.6 * nrows), layout="constrained")
        for i, name in enumerate(names):
            trials = result.runs[name].trials
            first, last = trials[0], trials[-1]
            ax = fig.add_subplot(nrows, ncols, i + 1, projection="3d")
            # the longest flown part of the desired path: a trial may have stopped early
            reference = max((first.reference, last.reference), key=len)
            lo, hi = _view_box(reference)
            ax.plot(*reference.T, "--", color=DESIRED_COLOR, lw=1.2, label="desired")
            clipped = False
            if len(trials) > 1:
                pts, c1 = _inside(first.states[:, :3], lo, hi)
                ax.plot(*pts.T, color=FIRST_TRIAL_COLOR, lw=1.2, label="trial 1")
                clipped |= c1
            pts, c2 = _inside(last.states[:, :3], lo, hi)
            clipped |= c2
            ax.plot(*pts.T, color=colors[name], lw=1.8, label=f"trial {len(trials)}")
            ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
            ax.set_box_aspect(tuple(np.maximum(hi - lo, 0.35 * np.max(hi - lo))), zoom=0.9)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.set_zlabel("z (m)")
            ax.xaxis.set_major_locator(MaxNLocator(5))
            ax.yaxis.set_major_locator(MaxNLocator(5))
            ax.zaxis.set_major_locator(MaxNLocator(4))
            rmse = f"3-D RMSE {first.rmse_3d():.3g} → {last.rmse_3d():.3g} m" \
                if len(trials) > 1 else f"3-D RMSE {last.rmse_3d():.3g} m"
            notes = [n for n in (_ended_early(last), "path leaves the view" if clipped else "")
                     if n]
            ax.set_title(f"{name}\n{rmse}" + (f"\n{'; '.join(notes)}" if notes else ""),
                         color=colors[name] if not notes else "#b00000")
            ax.legend(loc="upper left", fontsize=8)
    return fig


def _view_box(reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The desired path's bounding box grown by a margin, m: what the path panels show."""
    lo, hi = reference.min(axis=0), reference.max(axis=0)
    margin = max(0.1 * float(np.max(hi - lo)), 0.3)
    return lo - margin, hi + margin


def _inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, bool]:
    """``points`` with those outside the box set to NaN (3-D axes do not clip), and whether
    any was."""
    out = np.asarray(points, dtype=float).copy()
    outside = np.any((out < lo) | (out > hi), axis=1)
    out[outside] = np.nan
    return out, bool(np.any(outside))


def error_figure(result: Result) -> Figure | None:
    """Euclidean position error |e|(t) on a log scale, trial 1 and the last trial (m, s).

    A log scale keeps millimetre errors readable beside a controller that diverges; a
    trial that ended early stops at a cross and says so in the legend.
    """
    if not result.runs:
        return None
    colors = _colors(result)
    n_trials = max(len(r.trials) for r in result.runs.values())
    which = [0] if n_trials == 1 else [0, n_trials - 1]
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(len(which), 1, figsize=(10, 3.2 * len(which) + 0.6),
                                 sharex=True, sharey=True, layout="constrained", squeeze=False)
        positive = []
        notes: dict[str, list[tuple[int, str]]] = {}
        for ax, j in zip(axes[:, 0], which, strict=True):
            curves = {}
            for name, run in result.runs.items():
                if j >= len(run.trials):
                    continue
                t = run.trials[j]
                err = np.linalg.norm(t.position_error, axis=1)
                curves[name] = err
                positive.append(err[err > 0])
                ax.semilogy(t.times, np.where(err > 0, err, np.nan), color=colors[name], lw=1.0)
                if not t.status.ok:
                    ax.semilogy(t.times[-1], err[-1], "x", color=colors[name], ms=9, mew=2)
                    notes.setdefault(name, []).append((j + 1, _ended_early(t)))
            same = _coinciding(curves)
            ax.set_title(f"trial {j + 1}" + (f" (identical curves: {same})" if same else ""))
            ax.set_ylabel("|position error| (m)")
            _plain_log(ax)
            ax.grid(True, which="both", alpha=0.3)
        axes[-1, 0].set_xlabel("time (s)")
        values = np.concatenate(positive) if positive else np.array([])
        if values.size:
            # the lowest percentile, not the minimum: a start on the reference gives errors
            # near zero for the first samples that would squash everything else
            floor = 10.0 ** math.floor(math.log10(np.percentile(values, 1)))
            axes[0, 0].set_ylim(bottom=floor)
        fig.suptitle("position error, 3-D distance to the desired path")
        _outside_legend(fig, _controller_handles(
            result, {n: _join_notes(v) for n, v in notes.items()}))
    return fig


def _join_notes(notes: list[tuple[int, str]]) -> str:
    """'trials 1, 5 diverged at 0.1 s' from [(1, 'diverged at 0.1 s'), (5, ...)]: one line
    per distinct ending."""
    by_text: dict[str, list[int]] = {}
    for trial, text in notes:
        by_text.setdefault(text, []).append(trial)
    return "\n".join(f"trial{'s' if len(js) > 1 else ''} {', '.join(map(str, js))} {text}"
                     for text, js in by_text.items())


def _coinciding(curves: Mapping[str, np.ndarray]) -> str:
    """Groups of curves that are the same to plotting accuracy, e.g. 'mpc = mpc-ilc'.

    At trial 1 a learning controller has learned nothing yet and flies exactly as its
    feedback does; the later-drawn curve hides the other, which the title then says.
    """
    groups: list[list[str]] = []
    for name, c in curves.items():
        for g in groups:
            ref = curves[g[0]]
            if len(ref) == len(c) and np.allclose(ref, c, rtol=1e-6, atol=1e-9):
                g.append(name)
                break
        else:
            groups.append([name])
    return "; ".join(" = ".join(g) for g in groups if len(g) > 1)


def convergence_figure(result: Result) -> Figure | None:
    """RMSE per trial in x, y and z on a log scale (m); a cross marks a trial that ended
    early (its RMSE covers the flown part only)."""
    if not result.runs:
        return None
    colors = _colors(result)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(1, 3, figsize=(13, 4), layout="constrained")
        early = False
        for name, run in result.runs.items():
            r = np.array([t.rmse() for t in run.trials])
            it = np.arange(1, len(r) + 1)
            bad = np.array([not t.status.ok for t in run.trials])
            early |= bool(bad.any())
            for k, ax in enumerate(axes):
                ax.semilogy(it, r[:, k], "o-", ms=4, color=colors[name])
                if bad.any():
                    ax.semilogy(it[bad], r[bad, k], "x", ms=10, mew=2, color=colors[name])
        for k, ax in enumerate(axes):
            _plain_log(ax)
            ax.set_title(f"RMSE in {'xyz'[k]}")
            ax.set_xlabel("trial")
            ax.set_ylabel(f"RMSE in {'xyz'[k]} (m)")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(True, which="both", alpha=0.3)
        handles = _controller_handles(result)
        if early:
            handles.append(Line2D([], [], color="k", marker="x", ls="", ms=8, mew=2,
                                  label="trial ended early"))
        _outside_legend(fig, handles)
    return fig


def inputs_figure(result: Result) -> Figure | None:
    """The commanded inputs u1..u4 of each controller's last trial over time (N, N·m, s)."""
    if not result.runs:
        return None
    colors = _colors(result)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True, layout="constrained")
        for name, run in result.runs.items():
            t = run.trials[-1]
            for k, ax in enumerate(axes):
                ax.plot(t.times[:-1], t.inputs[:, k], lw=0.9, color=colors[name])
        for ax, label in zip(axes, _INPUT_LABELS, strict=True):
            ax.set_ylabel(label)
        axes[-1].set_xlabel("time (s)")
        axes[0].set_title("commanded inputs at each controller's last trial")
        _outside_legend(fig, _controller_handles(result))
    return fig


def learning_figure(result: Result) -> Figure | None:
    """Per trial: the worst position error, and where a controller reports them the horizon
    flown, the fraction of active constraints, the repeating-error estimate and the learning
    gain. A panel is drawn only when some controller has data for it; a hollow circle marks
    a trial after which a safety monitor rolled the learned memory back.
    """
    if not result.runs:
        return None
    runs = {n: list(r.trials) for n, r in result.runs.items()}
    longest = max(float(t.times[-1]) for ts in runs.values() for t in ts)
    panels = [
        _Panel("worst position error", "max |e| (m)", True, lambda t: t.max_error()),
        # a flat line at the full duration says nothing: only when some trial ended early
        _Panel("horizon flown", "horizon flown (s)", False, lambda t: float(t.times[-1]),
               lambda v: bool(np.any(v < longest - 1e-9))),
        _Panel("learning-update constraints", "active constraints (fraction)", False,
               lambda t: t.diagnostics.constraint_activity),
        _Panel("filtered repeating error", "repeating-error estimate (m)", True,
               lambda t: t.diagnostics.repeating_error),
        _Panel("learning gain", "gain scale (× nominal)", False,
               lambda t: t.diagnostics.learning_gain, lambda v: bool(np.any(v != 1.0))),
    ]
    shown = []
    for panel in panels:
        series = {n: np.array([_num(panel.value(t)) for t in ts]) for n, ts in runs.items()}
        finite = np.concatenate([s[np.isfinite(s)] for s in series.values()])
        if finite.size and panel.informative(finite):
            shown.append((panel, series))
    colors = _colors(result)
    rolled = any(t.diagnostics.rolled_back for ts in runs.values() for t in ts)
    with plt.rc_context(_STYLE):
        ncols = len(shown) if len(shown) <= 3 else math.ceil(len(shown) / 2)
        nrows = math.ceil(len(shown) / ncols)
        fig, grid = plt.subplots(nrows, ncols, figsize=(4.2 * ncols + 2.2, 3.6 * nrows + 0.2),
                                 layout="constrained", squeeze=False)
        for ax in grid.flat[len(shown):]:
            fig.delaxes(ax)  # an odd panel count leaves one cell of the grid: no empty axes
        for ax, (panel, series) in zip(grid.flat, shown, strict=False):
            for name, v in series.items():
                if not np.any(np.isfinite(v)):
                    continue
                it = np.arange(1, len(v) + 1)
                ax.plot(it, v, "o-", ms=4, color=colors[name])
                back = np.array([t.diagnostics.rolled_back for t in runs[name]])
                if back.any():
                    ax.plot(it[back], v[back], "o", ms=10, mfc="none", mew=1.5,
                            color=colors[name])
            finite = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in series.values()])
            # log only when the values span a decade; a narrow range reads better linear
            if panel.log and finite.size and finite.max() > 10 * finite.min():
                ax.set_yscale("log")
                _plain_log(ax)
            ax.set_title(panel.title)
            ax.set_xlabel("trial")
            ax.set_ylabel(panel.ylabel)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        handles = _controller_handles(result)
        if rolled:
            handles.append(Line2D([], [], color="k", marker="o", mfc="none", ls="", ms=9,
                                  label="memory rolled back"))
        _outside_legend(fig, handles)
    return fig


@dataclass(frozen=True)
class _Panel:
    """One per-trial panel: ``value(trial)`` (None = no data), drawn when some controller has
    a value and ``informative(values)`` holds for all the finite values."""

    title: str
    ylabel: str
    log: bool
    value: Callable[[TrialResult], float | None]
    informative: Callable[[np.ndarray], bool] = lambda v: True


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


#: Each figure's builder, by file name (slowest first).
_BUILDERS: dict[str, Callable[[Result], Figure | None]] = {
    "path3d.png": paths_figure, "error.png": error_figure,
    "convergence.png": convergence_figure, "inputs.png": inputs_figure,
    "learning.png": learning_figure}
