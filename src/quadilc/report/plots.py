"""Plots of an experiment: pure functions of the logs, written as PNG files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from quadilc.experiments.runner import ExperimentResult  # noqa: E402


def plot_all(result: ExperimentResult, out: Path) -> list[Path]:
    """Write the four standard figures into ``out``; returns their paths."""
    return [plot_paths(result, out / "path3d.png"), plot_errors(result, out / "error.png"),
            plot_convergence(result, out / "convergence.png"),
            plot_inputs(result, out / "inputs.png"), plot_learning(result, out / "learning.png")]


def plot_learning(result: ExperimentResult, path: Path) -> Path:
    """Per trial: horizon flown, constraint activity, filtered repeating-error estimate."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    panels = [("horizon flown (s)", lambda t: float(t.times[-1])),
              ("active constraints (fraction)", lambda t: t.diagnostics.constraint_activity),
              ("repeating-error estimate (m)", lambda t: t.diagnostics.repeating_error)]
    for ax, (title, value) in zip(axes, panels, strict=True):
        for name, run in result.runs.items():
            v = np.array([np.nan if (x := value(t)) is None else x for t in run.trials],
                         dtype=float)
            if np.any(np.isfinite(v)):
                ax.plot(np.arange(1, len(v) + 1), v, "o-", ms=3, label=name)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return _save(fig, path)


def plot_paths(result: ExperimentResult, path: Path) -> Path:
    names = list(result.runs)
    fig = plt.figure(figsize=(4 * len(names), 4))
    for i, name in enumerate(names):
        run = result.runs[name]
        ax = fig.add_subplot(1, len(names), i + 1, projection="3d")
        first, last = run.trials[0], run.trials[-1]
        ax.plot(*first.reference.T, "k--", lw=1, label="desired")
        ax.plot(*first.states[:, :3].T, lw=0.8, label="trial 1")
        ax.plot(*last.states[:, :3].T, lw=0.8, label=f"trial {len(run.trials)}")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
    fig.axes[0].legend(loc="upper left", fontsize=7)
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _last_trial_panels(result: ExperimentResult, path: Path, title: str,
                       labels: list[str], series) -> Path:  # type: ignore[no-untyped-def]
    """One panel per label; ``series(trial) -> (times, values (K, len(labels)))``."""
    fig, axes = plt.subplots(len(labels), 1, figsize=(9, 2 * len(labels) + 1), sharex=True)
    for name, run in result.runs.items():
        times, values = series(run.trials[-1])
        for k, ax in enumerate(axes):
            ax.plot(times, values[:, k], lw=0.8, label=name)
    for ax, label in zip(axes, labels, strict=True):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=3)
    return _save(fig, path)


def plot_errors(result: ExperimentResult, path: Path) -> Path:
    return _last_trial_panels(result, path, "position error at the last trial",
                              ["e_x (m)", "e_y (m)", "e_z (m)"],
                              lambda t: (t.times, t.position_error))


def plot_convergence(result: ExperimentResult, path: Path) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    for name, run in result.runs.items():
        r = run.rmse()
        it = np.arange(1, len(r) + 1)
        for k, ax in enumerate(axes):
            ax.semilogy(it, r[:, k], "o-", ms=3, label=name)
    for k, ax in enumerate(axes):
        ax.set_title(f"RMSE {'xyz'[k]}")
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("m")
    axes[0].legend(fontsize=7)
    return _save(fig, path)


def plot_inputs(result: ExperimentResult, path: Path) -> Path:
    return _last_trial_panels(result, path, "control inputs at the last trial",
                              ["u1 (N)", "u2 (N)", "u3 (N)", "u4 (N m)"],
                              lambda t: (t.times[:-1], t.inputs))
