"""What one trial returns: the log on the time grid and how it ended."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from quadilc.control.base import ControlDiagnostics


class ExitKind(StrEnum):
    COMPLETED = "completed"
    DIVERGED = "diverged"  # non-finite state or a safety bound crossed
    CRASHED = "crashed"  # hit the floor, or the controller failed
    STOPPED = "stopped"  # a safety stop: the deviation reached the configured stop distance


@dataclass(frozen=True)
class ExitStatus:
    kind: ExitKind
    time: float | None = None  # s, when it ended early
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.kind is ExitKind.COMPLETED

    def __str__(self) -> str:
        if self.ok:
            return "completed"
        return f"{self.kind.value} at t={self.time:.3f} s: {self.reason}"


@dataclass(frozen=True)
class TrialResult:
    """The log of one trial on its control grid; arrays cover only what was flown.

    Attributes:
        times: control instants, s, shape (K + 1,) (K = N unless the trial ended early).
        states: true plant state at those instants, shape (K + 1, 12).
        reference: desired position, m, shape (K + 1, 3); ``reference_yaw`` rad, (K + 1,).
        inputs: commanded input held over each period, shape (K, 4).
        applied_inputs: input the rotors produced at the start of each period, (K, 4).
        disturbances: disturbance at each control instant (N, N·m), shape (K, 6).
        status: how the trial ended.
        trial: index of the trial in its experiment (0-based).
        diagnostics: the controller's counts for the trial.
        events: the faults that acted during the trial, described.
        measurements: what the controller received at each period, (K, 12).
        rotor_states: the actuator state (rotor forces, N, for the paper model) at the
            control instants, (K + 1, 4).
        plant_states: the plant's own state at the control instants, (K + 1, P) (the
            12-state for the paper model).
    """

    times: np.ndarray
    states: np.ndarray
    reference: np.ndarray
    reference_yaw: np.ndarray
    inputs: np.ndarray
    applied_inputs: np.ndarray
    disturbances: np.ndarray
    status: ExitStatus
    trial: int = 0
    diagnostics: ControlDiagnostics = field(default_factory=ControlDiagnostics)
    events: tuple[str, ...] = ()
    measurements: np.ndarray = field(default_factory=lambda: np.zeros((0, 12)))
    rotor_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    plant_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 12)))

    @property
    def position_error(self) -> np.ndarray:
        """Flown minus desired position, m, shape (K + 1, 3)."""
        return self.states[:, :3] - self.reference

    def rmse(self) -> np.ndarray:
        """Root-mean-square position error per axis (x, y, z), m, over the flown samples."""
        return np.sqrt(np.mean(self.position_error ** 2, axis=0))

    def rmse_3d(self) -> float:
        """Root-mean-square Euclidean position error, m."""
        return float(np.sqrt(np.mean(np.sum(self.position_error ** 2, axis=1))))

    def max_error(self) -> float:
        """Worst Euclidean position error, m."""
        return float(np.max(np.linalg.norm(self.position_error, axis=1)))
