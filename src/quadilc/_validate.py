"""Small validation helpers shared by every component (errors name the field)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` naming ``name`` if it is not finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def positive(name: str, value: float) -> float:
    v = finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name}: must be > 0, got {v}")
    return v


def nonnegative(name: str, value: float) -> float:
    v = finite(name, value)
    if v < 0.0:
        raise ValueError(f"{name}: must be >= 0, got {v}")
    return v


def positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if value < 1:
        raise ValueError(f"{name}: must be >= 1, got {value}")
    return int(value)


def whole_periods(duration: float, control_period: float) -> int:
    """The number of control periods in ``duration`` (s), or a one-line ValueError naming
    ``duration`` when it is not a whole number of them."""
    ratio = positive("duration", duration) / positive("control_period", control_period)
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"duration: {duration} s is not a whole number of control "
                         f"periods ({control_period} s)")
    return int(round(ratio))


def vector(name: str, value: Sequence[float] | np.ndarray | float, size: int) -> np.ndarray:
    """A finite float vector of ``size`` entries (a scalar is broadcast)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected {size} values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite, got {arr.tolist()}")
    return arr


def array_shape(name: str, value: np.ndarray, trailing: tuple[int, ...]) -> np.ndarray:
    """A float array whose trailing dimensions equal ``trailing`` (any leading batch shape)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape[arr.ndim - len(trailing):] != trailing or arr.ndim < len(trailing):
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, trailing))}), "
                         f"got {arr.shape}")
    return arr
