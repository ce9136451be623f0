"""Fly every controller of an experiment over its trials; only learning memory crosses trials."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadilc.experiments.config import ExperimentConfig
from quadilc.experiments.registry import make_controller
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import run_trial


@dataclass(frozen=True)
class ControllerRun:
    name: str
    trials: list[TrialResult]
    wall_time: float  # s

    def rmse(self) -> np.ndarray:
        """(trials, 3) RMSE in x, y, z, m."""
        return np.array([t.rmse() for t in self.trials])


@dataclass(frozen=True)
class ExperimentResult:
    config: ExperimentConfig
    runs: dict[str, ControllerRun] = field(default_factory=dict)


def run_experiment(config: ExperimentConfig,
                   progress: Callable[[str, int], None] | None = None) -> ExperimentResult:
    """Every controller of ``config`` for ``config.trials`` trials on the same scenario.

    ``progress(controller, trial)`` is called after each trial.
    """
    result = ExperimentResult(config)
    sc = config.scenario
    for name in config.controllers:
        ctl = make_controller(name, sc.reference, config.model, sc.grid.control_period,
                              sc.grid.duration)
        start = time.perf_counter()
        trials = []
        for j in range(config.trials):
            trials.append(run_trial(sc, ctl, trial=j))
            if progress is not None:
                progress(name, j)
        result.runs[name] = ControllerRun(name, trials, time.perf_counter() - start)
    return result
