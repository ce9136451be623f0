"""What an experiment produced, independent of how it was configured or flown.

These types sit below both ``experiments/`` (which builds them by flying) and ``report/``
(which writes, reads, tabulates and draws them), so that reporting never needs the
configuration layer: a results directory is read back into an :class:`ExperimentResult`
without parsing its scenario (callers that need a :class:`~quadilc.sim.runner.Scenario`
re-parse ``config`` themselves).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quadilc.sim.result import TrialResult

__all__ = ["ControllerRun", "ExperimentResult"]


@dataclass(frozen=True)
class ControllerRun:
    """One controller's trials of an experiment, in order.

    Attributes:
        name: registered controller name.
        trials: one :class:`TrialResult` per trial (``trials[j].trial == j``).
        wall_time: seconds spent flying (and learning between) these trials.
    """

    name: str
    trials: list[TrialResult]
    wall_time: float  # s

    def rmse(self) -> np.ndarray:
        """(trials, 3) RMSE in x, y, z, m (over the flown part of each trial)."""
        return np.array([t.rmse() for t in self.trials])


@dataclass(frozen=True)
class ExperimentResult:
    """Every controller's trials of one experiment.

    Attributes:
        name: the experiment's name.
        raw_config: the scenario document it was flown from (the parsed TOML tables, as
            written to ``summary.json``); parse it with
            :func:`quadilc.experiments.config.parse_config` to get the scenario back.
        trials: trials per controller.
        seed: the experiment seed (``[experiment] seed``).
        runs: per controller name, in flight order.
    """

    name: str
    raw_config: dict[str, Any]
    trials: int
    seed: int = 0
    runs: dict[str, ControllerRun] = field(default_factory=dict)
