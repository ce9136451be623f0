"""Fly every controller of an experiment over its trials; only learning memory crosses trials."""

from __future__ import annotations

import time
from collections.abc import Callable

from quadilc.experiments.config import ExperimentConfig
from quadilc.experiments.registry import make_controller
from quadilc.results import ControllerRun, ExperimentResult
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import run_trial

__all__ = ["ControllerRun", "ExperimentResult", "run_experiment"]  # the types live in results

#: ``progress(controller, trial_result)``, called after each trial.
Progress = Callable[[str, TrialResult], None]


def run_experiment(config: ExperimentConfig,
                   progress: Progress | None = None) -> ExperimentResult:
    """Every controller of ``config`` for ``config.trials`` trials on the same scenario.

    ``progress(controller, trial_result)`` is called after each trial (the trial's index is
    ``trial_result.trial``).
    """
    result = ExperimentResult(config.name, config.raw, config.trials, config.seed)
    sc = config.scenario
    for name in config.controllers:
        ctl = make_controller(name, sc.reference, config.model, sc.grid.control_period,
                              sc.grid.duration)
        start = time.perf_counter()
        trials = []
        for j in range(config.trials):
            trials.append(run_trial(sc, ctl, trial=j))
            if progress is not None:
                progress(name, trials[-1])
        result.runs[name] = ControllerRun(name, trials, time.perf_counter() - start)
    return result
