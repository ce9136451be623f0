"""Flat-output containers, the :class:`Reference` protocol, yaw specifications and a jet-based
base class for references.

Conventions used throughout :mod:`quadilc.references`:

* World frame, ``(x, y, z)`` with ``z`` up; positions in m, time in s.
* Yaw in rad about world ``z`` (counter-clockwise seen from above, ``0`` along ``+x``).
* ``N`` is the number of requested evaluation times; a scalar time gives ``N = 1``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol, get_args, runtime_checkable

import numpy as np
import numpy.typing as npt

from .jets import DEFAULT_ORDER, Jet

__all__ = [
    "TANGENT_MIN_SPEED",
    "FlatOutput",
    "JetReference",
    "Reference",
    "YawMode",
    "YawSpec",
    "as_times",
]

FloatArray = npt.NDArray[np.float64]
YawMode = Literal["constant", "rate", "tangent"]

#: Horizontal speed (m/s) below which ``"tangent"`` yaw is considered undefined.
TANGENT_MIN_SPEED = 1e-6

_DERIV_NAMES = ("position", "velocity", "acceleration", "jerk", "snap")
_YAW_NAMES = ("yaw", "yaw_rate", "yaw_acceleration")


@dataclass(frozen=True, eq=False)
class FlatOutput:
    """Flat outputs of a quadrotor (position, yaw) and their time derivatives at ``N`` times.

    Attributes:
        position: shape ``(N, 3)``, m, world frame.
        velocity: shape ``(N, 3)``, m/s.
        acceleration: shape ``(N, 3)``, m/s².
        jerk: shape ``(N, 3)``, m/s³.
        snap: shape ``(N, 3)``, m/s⁴.
        yaw: shape ``(N,)``, rad.
        yaw_rate: shape ``(N,)``, rad/s.
        yaw_acceleration: shape ``(N,)``, rad/s².

    Inputs are converted to float64 arrays and their shapes are checked. ``eq=False`` because
    element-wise array comparison has no single truth value; compare fields explicitly.
    """

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray
    jerk: FloatArray
    snap: FloatArray
    yaw: FloatArray
    yaw_rate: FloatArray
    yaw_acceleration: FloatArray

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"position: must have shape (N, 3), got {pos.shape}")
        n = pos.shape[0]
        for name in _DERIV_NAMES:
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n, 3):
                raise ValueError(f"{name}: must have shape ({n}, 3), got {arr.shape}")
            object.__setattr__(self, name, arr)
        for name in _YAW_NAMES:
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n,):
                raise ValueError(f"{name}: must have shape ({n},), got {arr.shape}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.position.shape[0])

    @property
    def derivatives(self) -> FloatArray:
        """Position, velocity, acceleration, jerk, snap stacked: shape ``(5, N, 3)``."""
        return np.stack([self.position, self.velocity, self.acceleration, self.jerk, self.snap])


@runtime_checkable
class Reference(Protocol):
    """A trajectory reference: flat outputs as analytic functions of time.

    ``name`` is the registry key (see :data:`quadilc.references.REFERENCES`); ``period`` is the
    time in s after which position and its derivatives repeat, or ``None`` if they never do
    (yaw with a constant rate is not considered).
    """

    name: ClassVar[str]

    @property
    def period(self) -> float | None: ...

    def evaluate(self, t: npt.ArrayLike) -> FlatOutput:
        """Flat outputs at time(s) ``t`` (s): a scalar (``N = 1``) or a 1-D array (``N``)."""
        ...


def as_times(t: npt.ArrayLike) -> FloatArray:
    """Validate evaluation times: scalar -> shape ``(1,)``, 1-D array kept; must be finite."""
    try:
        arr = np.asarray(t, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"t: must be a real scalar or 1-D array, got {t!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1)
    elif arr.ndim != 1:
        raise ValueError(f"t: must be a scalar or 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("t: must be finite")
    return arr


# ---------------------------------------------------------------------- parameter validation
def real_param(
    name: str,
    value: object,
    *,
    gt: float | None = None,
    ge: float | None = None,
    nonzero: bool = False,
) -> float:
    """Return ``value`` as a finite float, or raise ``ValueError`` starting with ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v!r}")
    if gt is not None and not v > gt:
        raise ValueError(f"{name}: must be > {gt:g}, got {v!r}")
    if ge is not None and not v >= ge:
        raise ValueError(f"{name}: must be >= {ge:g}, got {v!r}")
    if nonzero and v == 0.0:
        raise ValueError(f"{name}: must be nonzero, got {v!r}")
    return v


def vector_param(name: str, value: object, size: int) -> tuple[float, ...]:
    """Return ``value`` as a tuple of ``size`` finite floats (lists/arrays from configs allowed)."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{name}: must be a sequence of {size} real numbers, got {value!r}")
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise ValueError(f"{name}: must be 1-D with {size} elements, got shape {value.shape}")
    items = value.tolist() if isinstance(value, np.ndarray) else list(value)
    if len(items) != size:
        raise ValueError(f"{name}: must have {size} elements, got {len(items)}")
    return tuple(real_param(f"{name}[{i}]", v) for i, v in enumerate(items))


# ---------------------------------------------------------------------- yaw
@dataclass(frozen=True)
class YawSpec:
    """How a reference's yaw is generated.

    Modes:
        ``"constant"``: yaw = ``value`` (rad), rate and acceleration 0.
        ``"rate"``: yaw = ``value * t`` (``value`` in rad/s), acceleration 0; not wrapped.
        ``"tangent"``: yaw = ``atan2(vy, vx)``, heading along the horizontal velocity, wrapped
            to ``(-pi, pi]``; its rate and acceleration come analytically from velocity,
            acceleration and jerk. Undefined where the horizontal speed is 0: evaluating at
            any time where it is below :data:`TANGENT_MIN_SPEED` raises ``ValueError``.
            ``value`` must be 0.
    """

    mode: YawMode
    value: float = 0.0

    def __post_init__(self) -> None:
        modes = get_args(YawMode)
        if self.mode not in modes:
            raise ValueError(f"mode: must be one of {list(modes)}, got {self.mode!r}")
        v = real_param("value", self.value)
        if self.mode == "tangent" and v != 0.0:
            raise ValueError(f"value: must be 0 for mode 'tangent', got {v!r}")
        object.__setattr__(self, "value", v)

    @classmethod
    def constant(cls, yaw: float = 0.0) -> YawSpec:
        """Constant yaw (rad)."""
        return cls("constant", yaw)

    @classmethod
    def rate(cls, yaw_rate: float) -> YawSpec:
        """Yaw growing at a constant rate (rad/s) from 0 at ``t = 0``."""
        return cls("rate", yaw_rate)

    @classmethod
    def tangent(cls) -> YawSpec:
        """Yaw along the horizontal velocity."""
        return cls("tangent")

    @classmethod
    def parse(cls, spec: object) -> YawSpec:
        """Build a spec from config-friendly forms.

        Accepts a :class:`YawSpec`, a real number (constant yaw, rad), a mode string
        (``"tangent"``, or ``"constant"``/``"rate"`` with value 0) or a mapping with keys
        ``mode`` and optionally ``value``. Errors are prefixed with ``yaw``.
        """
        if isinstance(spec, YawSpec):
            return spec
        try:
            if isinstance(spec, str):
                return cls(spec)  # type: ignore[arg-type]  # validated in __post_init__
            if isinstance(spec, Mapping):
                unknown = sorted(set(map(str, spec)) - {"mode", "value"})
                if unknown:
                    raise ValueError(f"{unknown[0]}: unknown key; expected 'mode', 'value'")
                if "mode" not in spec:
                    raise ValueError("mode: missing")
                return cls(**spec)
            if isinstance(spec, int | float | np.integer | np.floating) and not isinstance(
                spec, bool
            ):
                return cls("constant", float(spec))
        except ValueError as exc:
            raise ValueError(f"yaw.{exc}") from exc
        raise ValueError(
            f"yaw: must be a YawSpec, a number, a mode string or a mapping, got {spec!r}"
        )

    def evaluate(
        self,
        t: FloatArray,
        velocity: FloatArray,
        acceleration: FloatArray,
        jerk: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(yaw, yaw_rate, yaw_acceleration)``, each shape ``(N,)``.

        ``t`` has shape ``(N,)``; ``velocity``, ``acceleration`` and ``jerk`` have shape
        ``(N, 3)`` and are only used by ``"tangent"``.
        """
        n = t.shape[0]
        if self.mode == "constant":
            return np.full(n, self.value), np.zeros(n), np.zeros(n)
        if self.mode == "rate":
            return self.value * t, np.full(n, self.value), np.zeros(n)
        return _tangent_yaw(t, velocity, acceleration, jerk)


def _tangent_yaw(
    t: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    vx, vy = v[:, 0], v[:, 1]
    ax, ay = a[:, 0], a[:, 1]
    jx, jy = j[:, 0], j[:, 1]
    s = vx * vx + vy * vy
    speed = np.sqrt(s)
    if speed.size and np.min(speed) < TANGENT_MIN_SPEED:
        i = int(np.argmin(speed))
        raise ValueError(
            f"yaw: 'tangent' is undefined where the horizontal speed is below "
            f"{TANGENT_MIN_SPEED:g} m/s (speed {speed[i]:.3g} m/s at t={t[i]:.6g} s)"
        )
    # yaw' = (v x a)_z / |v|^2; differentiating, the a x a term vanishes.
    r = vx * ay - vy * ax
    rate = r / s
    r_dot = vx * jy - vy * jx
    s_dot = 2.0 * (vx * ax + vy * ay)
    acc = (r_dot - rate * s_dot) / s
    return np.arctan2(vy, vx), rate, acc


# ---------------------------------------------------------------------- jet-based references
Component = Jet | float


class JetReference:
    """Base for references written once as a position formula in time.

    Subclasses (frozen dataclasses) set ``name``, define a ``yaw: YawSpec`` field and implement
    :meth:`position_jet`, which maps the time jet ``t + h`` to the ``x, y, z`` jets (or plain
    floats for constant components). :meth:`evaluate` reads position..snap from the jets, so
    the derivatives are exact to rounding.
    """

    name: ClassVar[str] = ""
    yaw: YawSpec

    @property
    def period(self) -> float | None:
        """Period of position and its derivatives (s), or ``None`` if not periodic."""
        return None

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        """``(x, y, z)`` in m as jets of the time jet ``t`` (value shape ``(N,)``)."""
        raise NotImplementedError

    def evaluate(self, t: npt.ArrayLike) -> FlatOutput:
        """Flat outputs at time(s) ``t`` (s): a scalar gives ``N = 1``, a 1-D array ``N``."""
        times = as_times(t)
        n = times.shape[0]
        order = DEFAULT_ORDER
        derivs = np.zeros((order + 1, n, 3))
        for axis, comp in enumerate(self.position_jet(Jet.variable(times, order))):
            if isinstance(comp, Jet):
                derivs[:, :, axis] = np.broadcast_to(comp.derivatives(), (order + 1, n))
            else:
                derivs[0, :, axis] = comp
        yaw, yaw_rate, yaw_acc = self.yaw.evaluate(times, derivs[1], derivs[2], derivs[3])
        return FlatOutput(
            position=derivs[0],
            velocity=derivs[1],
            acceleration=derivs[2],
            jerk=derivs[3],
            snap=derivs[4],
            yaw=yaw,
            yaw_rate=yaw_rate,
            yaw_acceleration=yaw_acc,
        )

    def _validate_yaw(self) -> None:
        object.__setattr__(self, "yaw", YawSpec.parse(self.yaw))
