"""Concrete trajectory references.

Each reference is a frozen dataclass of its parameters, validated on construction, with the
position written once as a formula in time on :class:`~quadilc.references.jets.Jet`; velocity,
acceleration, jerk and snap are therefore exact (to rounding). Units: m, s, rad; world frame
with ``z`` up. Every reference takes a ``yaw`` :class:`~quadilc.references.base.YawSpec`
(default constant 0; numbers, mode strings and mappings are converted via
:meth:`YawSpec.parse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .base import Component, JetReference, YawSpec, real_param, vector_param
from .jets import Jet, sincos

__all__ = ["Circle", "FigureEight", "Helix", "Hover", "Lemniscate", "Step"]

_YAW0 = YawSpec("constant")


def _set(obj: object, name: str, value: object) -> None:
    # Frozen dataclasses forbid normal assignment; normalising in __post_init__ is the
    # documented escape hatch.
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class Lemniscate(JetReference):
    """The paper's lemniscate (figure eight in x-y, oscillating in z).

    ``x = a sin(wt) cos(wt) / (1 + sin^2(wt))``, ``y = b cos(wt) / (1 + sin^2(wt))``,
    ``z = c sin(wt) + z0``, with ``w = omega``. The defaults (``a=6, b=4, c=1 m``,
    ``omega=pi/5 rad/s``, ``z0=0 m``) reproduce the paper exactly; period ``2 pi / |omega|``
    (10 s by default).

    Attributes:
        a: x amplitude (m), > 0.
        b: y amplitude (m), > 0.
        c: z amplitude (m), >= 0.
        omega: angular rate (rad/s), nonzero (negative runs the curve backwards).
        z0: z offset (m).
        yaw: yaw specification.
    """

    name: ClassVar[str] = "lemniscate"

    a: float = 6.0
    b: float = 4.0
    c: float = 1.0
    omega: float = math.pi / 5.0
    z0: float = 0.0
    yaw: YawSpec = _YAW0

    def __post_init__(self) -> None:
        _set(self, "a", real_param("a", self.a, gt=0.0))
        _set(self, "b", real_param("b", self.b, gt=0.0))
        _set(self, "c", real_param("c", self.c, ge=0.0))
        _set(self, "omega", real_param("omega", self.omega, nonzero=True))
        _set(self, "z0", real_param("z0", self.z0))
        self._validate_yaw()

    @property
    def period(self) -> float:
        """``2 pi / |omega|`` (s)."""
        return 2.0 * math.pi / abs(self.omega)

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        s, c = sincos(self.omega * t)
        den = 1.0 + s * s
        return self.a * s * c / den, self.b * c / den, self.c * s + self.z0


@dataclass(frozen=True)
class Circle(JetReference):
    """Horizontal circle: ``x = cx + r cos(wt)``, ``y = cy + r sin(wt)``, ``z = altitude``.

    Attributes:
        radius: circle radius (m), > 0.
        omega: angular rate (rad/s), nonzero; positive is counter-clockwise seen from above.
        altitude: constant z (m).
        center: ``(cx, cy)`` (m).
        yaw: yaw specification.
    """

    name: ClassVar[str] = "circle"

    radius: float = 1.0
    omega: float = math.pi / 5.0
    altitude: float = 1.0
    center: tuple[float, float] = (0.0, 0.0)
    yaw: YawSpec = _YAW0

    def __post_init__(self) -> None:
        _set(self, "radius", real_param("radius", self.radius, gt=0.0))
        _set(self, "omega", real_param("omega", self.omega, nonzero=True))
        _set(self, "altitude", real_param("altitude", self.altitude))
        _set(self, "center", vector_param("center", self.center, 2))
        self._validate_yaw()

    @property
    def period(self) -> float:
        """``2 pi / |omega|`` (s)."""
        return 2.0 * math.pi / abs(self.omega)

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        s, c = sincos(self.omega * t)
        cx, cy = self.center
        return cx + self.radius * c, cy + self.radius * s, self.altitude


@dataclass(frozen=True)
class FigureEight(JetReference):
    """Lemniscate of Gerono in the x-y plane at constant altitude.

    ``x = cx + a sin(wt)``, ``y = cy + b sin(wt) cos(wt)``, ``z = altitude``; period
    ``2 pi / |omega|``.

    Attributes:
        a: x half-width (m), > 0.
        b: y scale (m), > 0 (the y half-width is ``b / 2``).
        omega: angular rate (rad/s), nonzero.
        altitude: constant z (m).
        center: ``(cx, cy)`` (m).
        yaw: yaw specification.
    """

    name: ClassVar[str] = "figure8"

    a: float = 2.0
    b: float = 2.0
    omega: float = math.pi / 5.0
    altitude: float = 1.0
    center: tuple[float, float] = (0.0, 0.0)
    yaw: YawSpec = _YAW0

    def __post_init__(self) -> None:
        _set(self, "a", real_param("a", self.a, gt=0.0))
        _set(self, "b", real_param("b", self.b, gt=0.0))
        _set(self, "omega", real_param("omega", self.omega, nonzero=True))
        _set(self, "altitude", real_param("altitude", self.altitude))
        _set(self, "center", vector_param("center", self.center, 2))
        self._validate_yaw()

    @property
    def period(self) -> float:
        """``2 pi / |omega|`` (s)."""
        return 2.0 * math.pi / abs(self.omega)

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        s, c = sincos(self.omega * t)
        cx, cy = self.center
        return cx + self.a * s, cy + self.b * s * c, self.altitude


@dataclass(frozen=True)
class Helix(JetReference):
    """Circle in x-y climbing at a constant rate.

    ``x = cx + r cos(wt)``, ``y = cy + r sin(wt)``, ``z = z0 + vz t``. Not periodic unless
    ``vz == 0`` (then ``period = 2 pi / |omega|``); the time per revolution is always
    ``2 pi / |omega|``.

    Attributes:
        radius: radius (m), > 0.
        omega: angular rate (rad/s), nonzero.
        vz: climb rate (m/s); negative descends.
        z0: altitude at ``t = 0`` (m).
        center: ``(cx, cy)`` (m).
        yaw: yaw specification.
    """

    name: ClassVar[str] = "helix"

    radius: float = 1.0
    omega: float = math.pi / 5.0
    vz: float = 0.1
    z0: float = 0.5
    center: tuple[float, float] = (0.0, 0.0)
    yaw: YawSpec = _YAW0

    def __post_init__(self) -> None:
        _set(self, "radius", real_param("radius", self.radius, gt=0.0))
        _set(self, "omega", real_param("omega", self.omega, nonzero=True))
        _set(self, "vz", real_param("vz", self.vz))
        _set(self, "z0", real_param("z0", self.z0))
        _set(self, "center", vector_param("center", self.center, 2))
        self._validate_yaw()

    @property
    def period(self) -> float | None:
        """``2 pi / |omega|`` (s) if ``vz == 0``, else ``None``."""
        return 2.0 * math.pi / abs(self.omega) if self.vz == 0.0 else None

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        s, c = sincos(self.omega * t)
        cx, cy = self.center
        return cx + self.radius * c, cy + self.radius * s, self.z0 + self.vz * t


@dataclass(frozen=True)
class Hover(JetReference):
    """A fixed point: all derivatives zero; ``period`` is ``None``.

    ``"tangent"`` yaw is rejected at construction, since the velocity is always zero.

    Attributes:
        point: ``(x, y, z)`` (m).
        yaw: yaw specification.
    """

    name: ClassVar[str] = "hover"

    point: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw: YawSpec = _YAW0

    def __post_init__(self) -> None:
        _set(self, "point", vector_param("point", self.point, 3))
        self._validate_yaw()
        if self.yaw.mode == "tangent":
            raise ValueError("yaw: 'tangent' is undefined for Hover (velocity is always zero)")

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        x, y, z = self.point
        return x, y, z


@dataclass(frozen=True)
class Step(JetReference):
    """Smoothed step from ``p0`` to ``p1`` starting at ``t_step`` and lasting ``duration``.

    ``p(t) = p0 + (p1 - p0) s(tau)``, ``tau = (t - t_step) / duration`` clipped to ``[0, 1]``,
    with the 9th-order polynomial ``s = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 +
    70 tau^9`` (``s' = 630 tau^4 (1 - tau)^4``). It is the lowest order whose derivatives 1..4
    all vanish at both ends, so velocity through snap are continuous; a 7th-order polynomial
    only makes velocity through jerk continuous and leaves a jump in snap.
    ``period`` is ``None``. ``"tangent"`` yaw is only defined strictly inside the transition.

    Attributes:
        p0: start point ``(x, y, z)`` (m).
        p1: end point ``(x, y, z)`` (m).
        t_step: start of the transition (s).
        duration: transition duration (s), > 0.
        yaw: yaw specification.
    """

    name: ClassVar[str] = "step"

    p0: tuple[float, float, float] = (0.0, 0.0, 1.0)
    p1: tuple[float, float, float] = (1.0, 0.0, 1.0)
    t_step: float = 1.0
    duration: float = 2.0
    yaw: YawSpec = _YAW0

    _COEFFS: ClassVar[tuple[float, ...]] = (126.0, -420.0, 540.0, -315.0, 70.0)  # tau^5..tau^9

    def __post_init__(self) -> None:
        _set(self, "p0", vector_param("p0", self.p0, 3))
        _set(self, "p1", vector_param("p1", self.p1, 3))
        _set(self, "t_step", real_param("t_step", self.t_step))
        _set(self, "duration", real_param("duration", self.duration, gt=0.0))
        self._validate_yaw()

    def blend_jet(self, t: Jet) -> Jet:
        """Blend ``s(tau)`` in ``[0, 1]`` as a jet of the time jet ``t``."""
        tau = (t - self.t_step) / self.duration
        poly = Jet.constant(0.0, t.order)
        for coef in reversed(self._COEFFS):  # Horner on tau^5 * (c5 + c6 tau + ...)
            poly = poly * tau + coef
        inner = poly * tau**5
        # Outside the transition the blend is exactly 0 or 1 with zero derivatives.
        outside = (tau.value < 0.0) | (tau.value > 1.0)
        coeffs = np.where(outside, 0.0, inner.coeffs)
        coeffs[0] = np.where(tau.value > 1.0, 1.0, coeffs[0])
        return Jet(coeffs)

    def position_jet(self, t: Jet) -> tuple[Component, Component, Component]:
        s = self.blend_jet(t)
        x0, y0, z0 = self.p0
        x1, y1, z1 = self.p1
        return x0 + (x1 - x0) * s, y0 + (y1 - y0) * s, z0 + (z1 - z0) * s
