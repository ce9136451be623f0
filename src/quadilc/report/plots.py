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
            plot_inputs(result, out / "inputs.png")]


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
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_errors(result: ExperimentResult, path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for name, run in result.runs.items():
        last = run.trials[-1]
        for k, ax in enumerate(axes):
            ax.plot(last.times, last.position_error[:, k], lw=0.8, label=name)
    for k, ax in enumerate(axes):
        ax.set_ylabel(f"e_{'xyz'[k]} (m)")
        ax.grid(alpha=0.3)
    axes[0].set_title("position error at the last trial")
    axes[-1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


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
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_inputs(result: ExperimentResult, path: Path) -> Path:
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    labels = ["u1 (N)", "u2 (N)", "u3 (N)", "u4 (N m)"]
    for name, run in result.runs.items():
        last = run.trials[-1]
        for k, ax in enumerate(axes):
            ax.plot(last.times[:-1], last.inputs[:, k], lw=0.7, label=name)
    for k, ax in enumerate(axes):
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
    axes[0].set_title("control inputs at the last trial")
    axes[-1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
