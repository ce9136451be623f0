"""Fly every controller of an experiment over its trials; only learning memory crosses trials."""

from __future__ import annotations

import time
from collections.abc import Callable

from quadilc.control.base import Controller
from quadilc.experiments.config import ExperimentConfig
from quadilc.learning.controller import LearningController
from quadilc.results import ControllerRun, ExperimentResult
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import run_trial

__all__ = ["ControllerRun", "ExperimentResult", "run_experiment"]  # the types live in results

#: ``progress(controller, trial_result)``, called after each trial.
Progress = Callable[[str, TrialResult], None]


#: ``hook(controller_name, controller)``: before the first trial (e.g. load a saved learning
#: memory) or after the last (e.g. save it).
Hook = Callable[[str, Controller], None]


def run_experiment(config: ExperimentConfig, progress: Progress | None = None,
                   setup: Hook | None = None, finish: Hook | None = None) -> ExperimentResult:
    """Every controller of ``config`` for ``config.trials`` trials on the same scenario.

    ``progress(controller, trial_result)`` is called after each trial (the trial's index is
    ``trial_result.trial``), ``setup`` before a controller's first trial and ``finish``
    after its last. A learning controller that continues a saved memory numbers its trials
    on from where that memory stopped (so random disturbances draw new realizations).
    """
    result = ExperimentResult(config.name, config.raw, config.trials, config.seed)
    sc = config.scenario
    for name in config.controllers:
        ctl = config.controller(name)
        if setup is not None:
            setup(name, ctl)
        first = ctl.trials_done if isinstance(ctl, LearningController) else 0
        start = time.perf_counter()
        trials = []
        for j in range(first, first + config.trials):
            trials.append(run_trial(sc, ctl, trial=j))
            if progress is not None:
                progress(name, trials[-1])
        result.runs[name] = ControllerRun(name, trials, time.perf_counter() - start)
        if finish is not None:
            finish(name, ctl)
    return result
