"""The contract every controller follows, so it can fly a plant it does not own.

A trial is ``begin_trial()``, then ``compute(t, state) -> u`` once per control period, then
``end_trial()``. ``state`` is the measured 12-vector ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (m, rad,
m/s, rad/s, world frame; φ̇ θ̇ ψ̇ are Euler-angle rates, docs/conventions.md) and
``u = [u1 u2 u3 u4]`` the paper's input (N, N, N, N·m). ``t`` is the time since the trial
began, s. The reference is given at construction. Learning controllers keep their memory
across ``begin_trial()`` and learn in ``end_trial()``.

Controllers with a compiled core also offer :class:`CompiledController`: the simulator then
flies a whole trial in compiled code (:mod:`quadilc.sim.loop`), bit-identical to calling
``compute`` period by period, and the learning layer linearizes the closed loop through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numba
import numpy as np

#: Bits a compiled controller step returns (:func:`controller_step`). FLAG_SLACK: an MPC's
#: soft output constraint was violated (its QP's slack ε was positive) at a solve this step.
FLAG_QP_FAILED, FLAG_SATURATED, FLAG_BAD_MEASUREMENT, FLAG_SLACK = 1, 2, 4, 8


@dataclass
class ControlDiagnostics:
    """Counts gathered over one trial.

    Attributes:
        steps: control periods computed.
        qp_failures: QPs the solver reported unsolved; the documented fallback was used.
        nonfinite_measurements: periods where the measured state was not finite; the last
            finite measurement (or a hover command) was used instead.
        saturated_steps: periods where the command had to be reduced to fit the rotor limits.
        slack_steps: periods where an MPC's QP needed its slack (a soft output constraint,
            the error bound over the horizon, was violated at the optimum).
        rolled_back: a learning controller's safety monitor rolled its memory back to the best
            trial after this one (and reduced its gain).
        learning_gain: the gain scale a learning controller will use for its next update.
        repeating_error: a cross-trial filter's estimate of the repeating error after this
            trial, 3-D RMS in m (None without a filter).
        constraint_activity: fraction of the learning update's constraints that are active
            (None for unconstrained laws).
        learning_step: RMS over the trial of the change a learning controller made to its
            feedforward for the next trial (the feedforward's units: m/s² for the cascade; a
            rollback's restore counts); 0.0 when the update found no step worth flying or
            did not learn from the trial; None for a feedback controller.
    """

    steps: int = 0
    qp_failures: int = 0
    nonfinite_measurements: int = 0
    saturated_steps: int = 0
    slack_steps: int = 0
    rolled_back: bool = False
    learning_gain: float = 1.0
    repeating_error: float | None = None
    constraint_activity: float | None = None
    learning_step: float | None = None

    def count(self, flags: int) -> None:
        """Count one step's FLAG_* bits (the per-call path of ``compute``: no arrays)."""
        self.steps += 1
        self.qp_failures += bool(flags & FLAG_QP_FAILED)
        self.saturated_steps += bool(flags & FLAG_SATURATED)
        self.nonfinite_measurements += bool(flags & FLAG_BAD_MEASUREMENT)
        self.slack_steps += bool(flags & FLAG_SLACK)

    def count_all(self, flags: np.ndarray) -> None:
        """Count the FLAG_* bits of many steps, (K,) int64, at once."""
        f = np.asarray(flags, dtype=np.int64)
        self.steps += int(f.size)
        self.qp_failures += int(np.count_nonzero(f & FLAG_QP_FAILED))
        self.saturated_steps += int(np.count_nonzero(f & FLAG_SATURATED))
        self.nonfinite_measurements += int(np.count_nonzero(f & FLAG_BAD_MEASUREMENT))
        self.slack_steps += int(np.count_nonzero(f & FLAG_SLACK))


#: What ``compute(t, state)`` takes and returns, for every controller (docs/conventions.md).
COMPUTE_DOC = """The input to hold over the next control period.

Args:
    t: s since this trial began (``begin_trial``); read as period ``round(t / T)``, which
        must be later than the last call's; at or beyond the trial's duration, before
        ``-T/2`` or not finite is refused.
    state: (12,) ``[x, y, z (m, world, z up), φ, θ, ψ (rad, Z-Y-X Euler), ẋ, ẏ, ż (m/s,
        world), φ̇, θ̇, ψ̇ (rad/s, Euler-angle rates, not body rates)]``; a non-finite
        entry is a sensor dropout (the last finite measurement is held).

Returns:
    (4,): ``[u1 thrust (N, body +z), u2 = F4 − F2 (N), u3 = F3 − F1 (N), u4 yaw moment
    (N·m)]``; with ``output = "rates"`` ``[thrust (N), p, q, r (rad/s, body)]``, with
    ``"attitude"`` ``[thrust (N), φ, θ, ψ (rad)]``.

Raises:
    ValueError / RuntimeError: one line naming what is wrong (shape, time, call order);
    a refused call does not use up its period.
"""


@runtime_checkable
class Controller(Protocol):
    """What the simulator, and any user's own loop, needs from a controller."""

    name: str
    control_period: float

    def begin_trial(self) -> None:
        """Clear per-trial state (estimates, integrators, warm starts); keep learned memory."""

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        ...

    def end_trial(self) -> None:
        """Close the trial; a learning controller updates its memory here."""

    @property
    def diagnostics(self) -> ControlDiagnostics:
        """Counts for the trial in progress (or just ended)."""
        ...


Controller.compute.__doc__ = COMPUTE_DOC


class KernelSpec(NamedTuple):
    """What a compiled controller gives the compiled loop for one trial.

    Attributes:
        bundle: the controller's kernel bundle (a NamedTuple with a registered
            :func:`controller_step`), including its reference tables.
        state: the controller state at the start of the trial (flat float array, C,),
            updated in place by every step.
        feedforward: (N, F) learned input added at each period (zeros for feedback alone).
    """

    bundle: Any
    state: np.ndarray
    feedforward: np.ndarray


class CompiledFlight(NamedTuple):
    """What a compiled trial showed the controller, period by period (K periods flown).

    Attributes:
        measurements: the measured 12-state the controller received, (K, 12).
        controller_states: the controller state before each step, (K, C).
        flags: the FLAG_* bits of each step, (K,) int64.
        commands: what the controller commanded at each step, (K, 4).
    """

    measurements: np.ndarray
    controller_states: np.ndarray
    flags: np.ndarray
    commands: np.ndarray


@runtime_checkable
class CompiledController(Controller, Protocol):
    """A controller whose step is a compiled kernel (:func:`controller_step`).

    ``run_trial`` calls ``begin_trial()``, ``kernel_spec()``, flies the whole trial in
    compiled code, hands what the controller saw back through ``absorb()``, then
    ``end_trial()``: the same side effects as ``compute`` once per period.
    """

    steps: int
    feedforward_size: int

    def kernel_spec(self) -> KernelSpec:
        """The bundle, initial controller state and feedforward of the trial beginning."""
        ...

    def absorb(self, flight: CompiledFlight) -> None:
        """Take in a trial flown in compiled code (after ``kernel_spec``)."""


def controller_step(bundle, k, meas, cs, ff, u_out):  # type: ignore[no-untyped-def]
    """One compiled control period: the input into ``u_out`` (4,), FLAG_* bits returned.

    ``k`` is the control period's index in the trial, ``meas`` the measured 12-state,
    ``cs`` the controller state (updated in place), ``ff`` (F,) the learned feedforward of
    this period. Dispatched on ``bundle``'s type (:func:`quadilc._dispatch.implements`);
    compiled code only.
    """
    raise NotImplementedError


@numba.njit(cache=True)
def step_controller(bundle, k, meas, cs, ff, u_out):  # type: ignore[no-untyped-def]
    """:func:`controller_step` callable from Python."""
    return controller_step(bundle, k, meas, cs, ff, u_out)


class TrialClock:
    """Checks the contract's call order and maps a trial time to its control period.

    ``compute`` before ``begin_trial``, a second ``end_trial``, a time that is not finite,
    negative, beyond the trial or not later than the previous period all raise
    ``ValueError`` or ``RuntimeError`` with one line saying which.
    """

    def __init__(self, control_period: float, steps: int):
        self.control_period = control_period
        self.steps = steps
        self.running = False
        self.last = -1

    def begin(self) -> None:
        self.running = True
        self.last = -1

    def period(self, t: float) -> int:
        """The control period ``round(t / T)`` of time ``t``, checked."""
        if not self.running:
            raise RuntimeError("compute: called outside a trial; call begin_trial() first")
        try:
            tt = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"t: expected a time in s, got {t!r}") from None
        if not math.isfinite(tt) or tt < -0.5 * self.control_period:
            raise ValueError(f"t: must be a finite time >= 0 s since the trial began, got {t!r}")
        periods = tt / self.control_period  # may be inf for a huge t: test before int()
        k = int(round(periods)) if periods < self.steps else self.steps
        if k >= self.steps:
            raise ValueError(f"t: {tt} s is beyond the trial ({self.steps} periods of "
                             f"{self.control_period} s); start each trial's clock at 0")
        if k <= self.last:
            raise ValueError(f"t: {tt} s is not after the previous call (period {self.last}); "
                             "time must advance by a control period per call")
        self.last = k
        return k

    def end(self) -> None:
        if not self.running:
            raise RuntimeError("end_trial: no trial in progress (begin_trial() first; "
                               "end_trial() once per trial)")
        self.running = False


def measured_state(state: object) -> np.ndarray:
    """``state`` as a float (12,) array, or a one-line ValueError (NaN entries allowed:
    controllers treat a non-finite measurement as a sensor dropout)."""
    try:
        arr = np.asarray(state, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"state: expected 12 numbers, got {type(state).__name__}") from None
    if arr.shape != (12,):
        raise ValueError(f"state: expected shape (12,), got {arr.shape}")
    return arr
