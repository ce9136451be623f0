"""The contract every controller follows, so it can fly a plant it does not own.

A trial is ``begin_trial()``, then ``compute(t, state) -> u`` once per control period, then
``end_trial()``. ``state`` is the measured 12-vector ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (m, rad,
m/s, rad/s, world frame) and ``u = [u1 u2 u3 u4]`` the paper's input (N, N, N, N·m). The
reference is given at construction. Learning controllers keep their memory across
``begin_trial()`` and learn in ``end_trial()``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class ControlDiagnostics:
    """Counts gathered over one trial.

    Attributes:
        steps: control periods computed.
        qp_failures: QPs the solver reported unsolved; the documented fallback was used.
        nonfinite_measurements: periods where the measured state was not finite; the last
            finite measurement (or a hover command) was used instead.
        saturated_steps: periods where the command had to be reduced to fit the rotor limits.
        rolled_back: a learning controller's safety monitor rolled its memory back to the best
            trial after this one (and reduced its gain).
        learning_gain: the gain scale a learning controller will use for its next update.
        repeating_error: a cross-trial filter's estimate of the repeating error after this
            trial, 3-D RMS in m (None without a filter).
        constraint_activity: fraction of the learning update's constraints that are active
            (None for unconstrained laws).
    """

    steps: int = 0
    qp_failures: int = 0
    nonfinite_measurements: int = 0
    saturated_steps: int = 0
    rolled_back: bool = False
    learning_gain: float = 1.0
    repeating_error: float | None = None
    constraint_activity: float | None = None


@runtime_checkable
class Controller(Protocol):
    """What the simulator, and any user's own loop, needs from a controller."""

    name: str
    control_period: float

    def begin_trial(self) -> None:
        """Clear per-trial state (estimates, integrators, warm starts); keep learned memory."""

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        """The input (4,) to hold over the next period, from the time (s) and state (12,)."""
        ...

    def end_trial(self) -> None:
        """Close the trial; a learning controller updates its memory here."""

    @property
    def diagnostics(self) -> ControlDiagnostics:
        """Counts for the trial in progress (or just ended)."""
        ...
