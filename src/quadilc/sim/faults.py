"""Faults within a trial: configurable events the controller is not told about.

Each fault acts over ``[start, end)`` (s, ``end`` = inf for "until the end"):

- :class:`RotorLoss` — one rotor produces only ``efficiency`` of its commanded force.
- :class:`MeasurementDropout` — the controller receives the last delivered measurement
  again (``mode = "hold"``, a frozen sensor) or a NaN vector (``mode = "nan"``).
- :class:`GustBurst` — an extra constant force (N, world frame, entering like ``d``: as
  −force/m) beyond the design envelope.
- :class:`ActuatorSaturation` — every rotor's maximum force is lowered to
  ``max_rotor_thrust`` (N), e.g. a sagging battery.

:func:`schedule` turns a tuple of faults into per-period arrays the runner applies; the
trial's result lists what happened in ``TrialResult.events``.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from typing import Literal

import numpy as np

from quadilc._validate import finite, nonnegative, vector
from quadilc.sim.grid import TimeGrid


def _window(start: float, end: float) -> None:
    nonnegative("start", start)
    if isinstance(end, bool) or not isinstance(end, int | float) or math.isnan(end):
        raise ValueError(f"end: expected a number, got {end!r}")
    if end <= start:
        raise ValueError(f"end: must be after start ({start}), got {end}")


@dataclass(frozen=True)
class RotorLoss:
    rotor: int
    start: float
    end: float = math.inf
    efficiency: float = 0.5

    def __post_init__(self) -> None:
        if isinstance(self.rotor, bool) or self.rotor not in (0, 1, 2, 3):
            raise ValueError(f"rotor: expected 0, 1, 2 or 3, got {self.rotor!r}")
        _window(self.start, self.end)
        e = finite("efficiency", self.efficiency)
        if not 0.0 <= e <= 1.0:
            raise ValueError(f"efficiency: must be in [0, 1], got {e}")

    def describe(self) -> str:
        return f"rotor {self.rotor + 1} at {self.efficiency:.0%} from {self.start} s"


@dataclass(frozen=True)
class MeasurementDropout:
    start: float
    end: float
    mode: Literal["hold", "nan"] = "nan"

    def __post_init__(self) -> None:
        _window(self.start, self.end)
        if self.mode not in ("hold", "nan"):
            raise ValueError(f"mode: expected 'hold' or 'nan', got {self.mode!r}")

    def describe(self) -> str:
        return f"measurement {self.mode} from {self.start} s to {self.end} s"


@dataclass(frozen=True)
class GustBurst:
    start: float
    end: float
    force: tuple[float, float, float] = (5.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _window(self.start, self.end)
        object.__setattr__(self, "force", tuple(vector("force", self.force, 3).tolist()))

    def describe(self) -> str:
        return f"gust {list(self.force)} N from {self.start} s to {self.end} s"


@dataclass(frozen=True)
class ActuatorSaturation:
    start: float
    end: float
    max_rotor_thrust: float = 2.5

    def __post_init__(self) -> None:
        _window(self.start, self.end)
        if finite("max_rotor_thrust", self.max_rotor_thrust) <= 0:
            raise ValueError(f"max_rotor_thrust: must be > 0, got {self.max_rotor_thrust}")

    def describe(self) -> str:
        return (f"rotors capped at {self.max_rotor_thrust} N from {self.start} s "
                f"to {self.end} s")


Fault = RotorLoss | MeasurementDropout | GustBurst | ActuatorSaturation
FAULTS: dict[str, type] = {"rotor_loss": RotorLoss, "measurement_dropout": MeasurementDropout,
                           "gust_burst": GustBurst, "actuator_saturation": ActuatorSaturation}

MEAS_OK, MEAS_HOLD, MEAS_NAN = 0, 1, 2


@dataclass(frozen=True)
class FaultSchedule:
    """Per control period: rotor efficiency (N, 4), rotor ceiling (N,), measurement mode (N,)."""

    efficiency: np.ndarray
    max_rotor_thrust: np.ndarray
    measurement: np.ndarray
    extra_force: np.ndarray  # (2 N S + 1, 3) on the half-step grid, N


def schedule(faults: tuple[Fault, ...], grid: TimeGrid, f_max: float) -> FaultSchedule:
    """Per-period arrays for ``faults`` on ``grid`` (``f_max``: the vehicle's own ceiling)."""
    t = grid.times[:-1]
    th = grid.half_step_times
    eff = np.ones((len(t), 4))
    ceiling = np.full(len(t), float(f_max))
    meas = np.zeros(len(t), dtype=np.int64)
    force = np.zeros((len(th), 3))
    for f in faults:
        on = (t >= f.start) & (t < f.end)
        if isinstance(f, RotorLoss):
            eff[on, f.rotor] *= f.efficiency
        elif isinstance(f, MeasurementDropout):
            meas[on] = MEAS_HOLD if f.mode == "hold" else MEAS_NAN
        elif isinstance(f, GustBurst):
            force[(th >= f.start) & (th < f.end)] += np.asarray(f.force)
        else:
            ceiling[on] = np.minimum(ceiling[on], f.max_rotor_thrust)
    return FaultSchedule(eff, ceiling, meas, force)


def make_fault(spec: dict, path: str = "faults") -> Fault:  # type: ignore[type-arg]
    """Build a fault from ``{"type": name, **fields}`` with errors naming the key."""
    params = dict(spec)
    kind = params.pop("type", None)
    if kind not in FAULTS:
        raise ValueError(f"{path}.type: expected one of {', '.join(FAULTS)}, got {kind!r}")
    cls = FAULTS[kind]
    allowed = {f.name for f in fields(cls)}
    for key in params:
        if key not in allowed:
            raise ValueError(f"{path}.{key}: unknown key; expected one of "
                             f"{', '.join(sorted(allowed))}")
    for f in fields(cls):
        if (f.name not in params and f.default is MISSING
                and f.default_factory is MISSING):
            raise ValueError(f"{path}.{f.name}: missing (a {kind} fault needs it)")
    try:
        fault: Fault = cls(**params)
    except TypeError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}.{exc}") from None
    return fault
