"""The fixed time grid of a trial."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadilc._validate import positive_int, whole_periods


@dataclass(frozen=True)
class TimeGrid:
    """Duration, control period and plant sub-steps of a trial.

    Attributes:
        duration: trial length, s; a whole number of control periods.
        control_period: the controller's period, s (the base rate of every loop).
        plant_substeps: RK4 steps of the plant inside each control period (≥ 1).
    """

    duration: float = 20.0
    control_period: float = 0.01
    plant_substeps: int = 10

    def __post_init__(self) -> None:
        whole_periods(self.duration, self.control_period)
        positive_int("plant_substeps", self.plant_substeps)

    @property
    def steps(self) -> int:
        """Number of control periods N."""
        return int(round(self.duration / self.control_period))

    @property
    def plant_dt(self) -> float:
        """RK4 step, s."""
        return self.control_period / self.plant_substeps

    @property
    def times(self) -> np.ndarray:
        """Control instants ``k T``, k = 0..N, shape (N + 1,)."""
        return np.arange(self.steps + 1) * self.control_period

    @property
    def half_step_times(self) -> np.ndarray:
        """Times of every RK4 stage: half plant steps, shape (2 N S + 1,)."""
        return np.arange(2 * self.steps * self.plant_substeps + 1) * (0.5 * self.plant_dt)
