"""Disturbance contract, sign/unit conventions and shared validation helpers.

Conventions (shared by every model in :mod:`quadilc.disturbances`)
-------------------------------------------------------------------
A disturbance is a 6-vector ``d = [dx, dy, dz, dphi, dtheta, dpsi]`` per time sample:

* ``dx, dy, dz`` are forces in N expressed in the **world (inertial) frame**;
* ``dphi, dtheta, dpsi`` are torques in N*m about the body roll/pitch/yaw axes.

It enters the plant with a **minus sign**, exactly as in the paper's model::

    xddot   = (...) u1/m - dx/m        phiddot = (...)/Ix - dphi/Ix
    yddot   = (...) u1/m - dy/m        thetaddot = (...)/Iy - dtheta/Iy
    zddot   = cphi ctheta u1/m - g - dz/m    psiddot = (...)/Iz - dpsi/Iz

so a *positive* ``dx`` pushes the vehicle towards *negative* x. The paper's disturbance is
``D(t) = 10 + 20 sin(2 pi t)`` on every channel (:class:`PaperDisturbance`).

Time grid
---------
``realize(times, trial)`` takes a 1-D float array of times in s, monotone non-decreasing, and
returns a fresh float64 array of shape ``(len(times), 6)``. The simulator passes a uniform grid
of half plant steps (so an RK4 integrator finds the value at its mid-points), and the stochastic
models rely on the spacing of that grid: call them once per trial with the whole grid rather
than piecewise, because every call restarts the random process.

Randomness
----------
Random components hold an integer ``seed`` and build their generator inside each call:
``np.random.default_rng([seed, trial])``, or ``np.random.default_rng(seed)`` when
``repeat=True`` (the same realization in every trial of a learning experiment). No global RNG and
no state between calls, so the same ``(seed, trial)`` gives bit-identical arrays. Caveat: two
components built with the *same* seed draw the *same* normal stream and are therefore
correlated; give each random component of an experiment its own seed.
"""

from numbers import Integral, Real
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

__all__ = [
    "N_CHANNELS",
    "N_STATES",
    "Disturbance",
    "FloatArray",
    "as_flag",
    "as_scalar",
    "as_seed",
    "as_times",
    "as_trial",
    "as_vector",
    "make_rng",
    "varies_by_trial",
]

N_CHANNELS = 6
"""Number of disturbance channels: [dx, dy, dz] in N (world frame), [dphi, dtheta, dpsi] in N*m."""

N_STATES = 12
"""Size of the measured state [x y z phi theta psi xdot ydot zdot phidot thetadot psidot]."""

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class Disturbance(Protocol):
    """Anything that maps a time grid (and a trial index) to disturbance samples.

    ``realize(times, trial)``: ``times`` is a 1-D array of times in s (monotone non-decreasing);
    ``trial`` is the 0-based trial index of a learning experiment (ignored by deterministic
    models). Returns float64 of shape ``(len(times), 6)`` in N (world-frame forces) and N*m
    (torques), entering the plant as ``-d/m`` and ``-d/I``.
    """

    def realize(self, times: np.ndarray, trial: int = 0) -> np.ndarray: ...


def varies_by_trial(disturbance: object) -> bool:
    """Whether ``disturbance``'s realization depends on the trial index.

    A model says so with a ``varies_by_trial`` attribute (the library's do: deterministic
    models and ``repeat=True`` gusts do not vary); one without it is taken to vary. The
    simulator realizes a disturbance that does not vary once per grid and reuses it.
    """
    return bool(getattr(disturbance, "varies_by_trial", True))


# --------------------------------------------------------------------------- validation helpers
# Every message starts with the field name so that the config layer can prefix the path of the
# offending entry ("disturbance.parts[1].gains: ...").


def _describe(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def as_vector(
    name: str,
    value: object,
    size: int,
    *,
    allow_scalar: bool = False,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """Validate a real vector of ``size`` finite entries and return it as a tuple of floats.

    Lists, tuples and arrays are accepted; with ``allow_scalar`` a scalar is broadcast. Strings,
    booleans and ragged input are rejected rather than coerced (``np.asarray("1", float)`` would
    silently parse a config typo). Tuples keep the frozen dataclasses hashable and immutable.
    """
    want = f"a scalar or {size} finite values" if allow_scalar else f"{size} finite values"
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise ValueError(f"{name}: expected {want}, got {_describe(value)}") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected {want}, got {_describe(value)}")
    arr = raw.astype(np.float64)
    if arr.ndim == 0 and allow_scalar:
        arr = np.full(size, float(arr))
    if arr.ndim != 1:
        raise ValueError(f"{name}: expected {want}, got an array of shape {arr.shape}")
    if arr.shape[0] != size:
        raise ValueError(f"{name}: expected {want}, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {want}, got non-finite entries {arr.tolist()}")
    if nonnegative and np.any(arr < 0.0):
        raise ValueError(f"{name}: expected non-negative values, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


def as_scalar(
    name: str, value: object, *, positive: bool = False, nonnegative: bool = False
) -> float:
    """Validate a finite real scalar (optionally > 0 or >= 0) and return it as ``float``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, Real):
        raise ValueError(f"{name}: expected a finite real number, got {_describe(value)}")
    out = float(value)
    if not np.isfinite(out):
        raise ValueError(f"{name}: expected a finite real number, got {out}")
    if positive and out <= 0.0:
        raise ValueError(f"{name}: expected a value > 0, got {out}")
    if nonnegative and out < 0.0:
        raise ValueError(f"{name}: expected a value >= 0, got {out}")
    return out


def _as_count(name: str, value: object, what: str) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral):
        raise ValueError(f"{name}: expected {what}, got {_describe(value)}")
    out = int(value)
    if out < 0:
        raise ValueError(f"{name}: expected {what}, got {out}")
    return out


def as_seed(name: str, value: object) -> int:
    """Validate a seed: a non-negative integer (what ``np.random.SeedSequence`` accepts)."""
    return _as_count(name, value, "a non-negative integer seed")


def as_trial(trial: object) -> int:
    """Validate a trial index: a non-negative integer."""
    return _as_count("trial", trial, "a non-negative integer trial index")


def as_flag(name: str, value: object) -> bool:
    """Validate a boolean; strings such as ``"false"`` are rejected (``bool("false")`` is True)."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name}: expected a boolean, got {_describe(value)}")
    return bool(value)


def as_times(times: object) -> FloatArray:
    """Validate a time grid (1-D, finite, monotone non-decreasing; s) and return it as float64."""
    try:
        raw = np.asarray(times)
    except (TypeError, ValueError):
        raise ValueError(f"times: expected a 1-D array of times, got {_describe(times)}") from None
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"times: expected a 1-D array of real times, got dtype {raw.dtype}")
    t = raw.astype(np.float64)
    if t.ndim != 1:
        raise ValueError(f"times: expected a 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("times: expected finite values")
    if t.size > 1 and np.any(np.diff(t) < 0.0):
        raise ValueError("times: expected a monotone non-decreasing grid")
    return t


def make_rng(seed: int, trial: int, repeat: bool) -> np.random.Generator:
    """Generator for one realization: ``default_rng(seed)`` if ``repeat`` else ``[seed, trial]``.

    Built afresh on every call so that results depend only on ``(seed, trial)``.
    """
    if repeat:
        return np.random.default_rng(seed)
    return np.random.default_rng([seed, trial])
