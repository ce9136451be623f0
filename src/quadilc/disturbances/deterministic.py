"""Deterministic disturbance models and composition.

All models return ``(len(times), 6)`` float64 arrays ``[dx, dy, dz, dphi, dtheta, dpsi]`` in N
(world-frame forces) and N*m (torques), entering the plant as ``-d/m`` and ``-d/I`` (see
:mod:`quadilc.disturbances.base`). They ignore ``trial``: a repeating disturbance is exactly what
iterative learning control is designed to learn out.
"""

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np
import numpy.typing as npt

from quadilc.disturbances.base import (
    N_CHANNELS,
    Disturbance,
    FloatArray,
    as_scalar,
    as_times,
    as_vector,
    varies_by_trial,
)

__all__ = ["Constant", "PaperDisturbance", "Sinusoid", "Step", "Sum", "Zero"]

_ZEROS6 = (0.0,) * N_CHANNELS


@numba.njit(cache=True)
def _add_outer(profile, gains, out):  # type: ignore[no-untyped-def]
    """``out[i, j] += profile[i] * gains[j]``: ``total += profile[:, None] * gains[None, :]``
    in one pass, without the (n, 6) sample (the same two roundings per element)."""
    for i in range(profile.shape[0]):
        p = profile[i]
        for j in range(gains.shape[0]):
            out[i, j] += p * gains[j]


def add_realization(part: Disturbance, times: FloatArray, trial: int, out: FloatArray,
                    name: str = "disturbance") -> None:
    """``out += part.realize(times, trial)``, exactly, in place.

    A model with an ``add_to(times, trial, out)`` method (the library's stochastic and
    per-channel-scaled ones) adds its samples without building them: on the simulator's
    (2 N S + 1)-sample grids the temporaries cost more than the arithmetic. Any other
    :class:`~quadilc.disturbances.base.Disturbance` goes through ``realize``. ``times`` is
    validated float64 (:func:`~quadilc.disturbances.base.as_times`); ``out`` is
    (len(times), 6) float64, C-contiguous; ``name`` is what an error about the part says.

    Raises:
        ValueError: ``realize`` returned another shape than ``out``'s.
    """
    add = getattr(part, "add_to", None)
    if add is not None:
        add(times, trial, out)
        return
    sample = np.asarray(part.realize(times, trial), dtype=np.float64)
    # A wrongly shaped part would otherwise broadcast silently, e.g. a (6,) vector.
    if sample.shape != out.shape:
        raise ValueError(f"{name}: realize returned shape {sample.shape}, expected {out.shape}")
    out += sample


@dataclass(frozen=True)
class PaperDisturbance:
    """The paper's disturbance, ``d_i(t) = gains_i * (offset + amplitude * sin(2 pi f t))``.

    With the defaults this is ``D(t) = 10 + 20 sin(2 pi t)`` on every channel: 10..30 N on the
    forces and N*m on the torques (t = 0 gives 10, t = 0.25 s gives 30).

    Attributes:
        gains: per-channel scale, 6 finite values (dimensionless); stored as a tuple. Use it to
            switch channels off or rescale the torque channels.
        offset: constant part, N (forces) / N*m (torques) before the gain.
        amplitude: sinusoid amplitude, same units as ``offset``.
        frequency: sinusoid frequency in Hz, > 0.
    """

    varies_by_trial: ClassVar[bool] = False  # trial is ignored

    gains: npt.ArrayLike = (1.0,) * N_CHANNELS
    offset: float = 10.0
    amplitude: float = 20.0
    frequency: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", as_vector("gains", self.gains, N_CHANNELS))
        object.__setattr__(self, "offset", as_scalar("offset", self.offset))
        object.__setattr__(self, "amplitude", as_scalar("amplitude", self.amplitude))
        object.__setattr__(self, "frequency", as_scalar("frequency", self.frequency, positive=True))

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Samples at ``times`` (s), shape ``(len(times), 6)``; ``trial`` is ignored."""
        t = as_times(times)
        return self._profile(t)[:, None] * np.asarray(self.gains, dtype=np.float64)[None, :]

    def add_to(self, times: FloatArray, trial: int, out: FloatArray) -> None:
        """``out += realize(times)`` without building the sample (``times`` validated)."""
        _add_outer(self._profile(times), np.asarray(self.gains, dtype=np.float64), out)

    def _profile(self, t: FloatArray) -> FloatArray:
        # numpy's sin, as before: the compiled one may round differently
        return self.offset + self.amplitude * np.sin(2.0 * math.pi * self.frequency * t)


@dataclass(frozen=True)
class Constant:
    """A constant disturbance ``d(t) = value``.

    Attributes:
        value: 6 finite values, N (world-frame forces) and N*m (torques); stored as a tuple.
    """

    varies_by_trial: ClassVar[bool] = False  # trial is ignored

    value: npt.ArrayLike

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", as_vector("value", self.value, N_CHANNELS))

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Samples at ``times`` (s), shape ``(len(times), 6)``; ``trial`` is ignored."""
        t = as_times(times)
        return np.tile(np.asarray(self.value, dtype=np.float64), (t.size, 1))


@dataclass(frozen=True)
class Sinusoid:
    """Per-channel sinusoid ``d_i(t) = offset_i + amplitude_i * sin(2 pi f t + phase_i)``.

    Attributes:
        amplitude: 6 finite values, N / N*m.
        frequency: common frequency in Hz, > 0.
        phase: phase in rad, a scalar (broadcast) or 6 values; stored as a 6-tuple.
        offset: 6 finite values, N / N*m (default 0).
    """

    varies_by_trial: ClassVar[bool] = False  # trial is ignored

    amplitude: npt.ArrayLike
    frequency: float
    phase: npt.ArrayLike = 0.0
    offset: npt.ArrayLike = _ZEROS6

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", as_vector("amplitude", self.amplitude, N_CHANNELS))
        object.__setattr__(self, "frequency", as_scalar("frequency", self.frequency, positive=True))
        object.__setattr__(
            self, "phase", as_vector("phase", self.phase, N_CHANNELS, allow_scalar=True)
        )
        object.__setattr__(self, "offset", as_vector("offset", self.offset, N_CHANNELS))

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Samples at ``times`` (s), shape ``(len(times), 6)``; ``trial`` is ignored."""
        t = as_times(times)
        amplitude = np.asarray(self.amplitude, dtype=np.float64)
        phase = np.asarray(self.phase, dtype=np.float64)
        offset = np.asarray(self.offset, dtype=np.float64)
        angle = 2.0 * math.pi * self.frequency * t[:, None] + phase[None, :]
        return offset[None, :] + amplitude[None, :] * np.sin(angle)


@dataclass(frozen=True)
class Step:
    """A step ``d(t) = before`` for ``t < time`` and ``d(t) = value`` for ``t >= time``.

    The switch is right-continuous: the sample at exactly ``t == time`` already has ``value``.
    An RK4 step straddling the switch sees a discontinuity; the simulator's half-step grid makes
    the switch land on a grid point when ``time`` is a multiple of half the plant step.

    Attributes:
        time: switching time in s (finite, any sign).
        value: 6 finite values after the switch, N / N*m.
        before: 6 finite values before the switch, N / N*m (default 0).
    """

    varies_by_trial: ClassVar[bool] = False  # trial is ignored

    time: float
    value: npt.ArrayLike
    before: npt.ArrayLike = _ZEROS6

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", as_scalar("time", self.time))
        object.__setattr__(self, "value", as_vector("value", self.value, N_CHANNELS))
        object.__setattr__(self, "before", as_vector("before", self.before, N_CHANNELS))

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Samples at ``times`` (s), shape ``(len(times), 6)``; ``trial`` is ignored."""
        t = as_times(times)
        after = (t >= self.time)[:, None]
        value = np.asarray(self.value, dtype=np.float64)[None, :]
        before = np.asarray(self.before, dtype=np.float64)[None, :]
        return np.where(after, value, before).astype(np.float64)


@dataclass(frozen=True)
class Zero:
    """No disturbance: all-zero samples of shape ``(len(times), 6)``."""

    varies_by_trial: ClassVar[bool] = False  # trial is ignored

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Zeros of shape ``(len(times), 6)``; ``trial`` is ignored."""
        t = as_times(times)
        return np.zeros((t.size, N_CHANNELS), dtype=np.float64)


@dataclass(frozen=True)
class Sum:
    """Sum of component disturbances, ``d(t) = sum_k parts[k](t)`` (composition, not subclassing).

    ``trial`` is forwarded to every part, so a sum of a deterministic profile and a gust varies
    from trial to trial only through the gust. An empty sum is zero.

    Attributes:
        parts: a sequence of :class:`~quadilc.disturbances.base.Disturbance` objects; stored as a
            tuple (the sum is hashable when its parts are).
    """

    parts: tuple[Disturbance, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.parts, list | tuple):
            raise ValueError(
                f"parts: expected a sequence of disturbances, got {type(self.parts).__name__}"
            )
        for i, part in enumerate(self.parts):
            if not isinstance(part, Disturbance):
                raise ValueError(
                    f"parts[{i}]: expected a disturbance with realize(times, trial), "
                    f"got {type(part).__name__}"
                )
        object.__setattr__(self, "parts", tuple(self.parts))

    @property
    def varies_by_trial(self) -> bool:
        """Whether any part varies from trial to trial."""
        return any(varies_by_trial(p) for p in self.parts)

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Sum of the parts' samples at ``times`` (s), shape ``(len(times), 6)``."""
        t = as_times(times)
        total = np.zeros((t.size, N_CHANNELS), dtype=np.float64)
        # each part added in turn, in order (a sum inside a sum is realized on its own
        # first, as before: adding its parts here would round differently)
        for i, part in enumerate(self.parts):
            add_realization(part, t, trial, total, f"parts[{i}]")
        return total


@dataclass(frozen=True)
class Scaled:
    """``factor`` times another disturbance (amplitude sweeps without rewriting its spec).

    Attributes:
        part: the disturbance scaled.
        factor: the multiplier (finite, ≥ 0).
    """

    part: Disturbance
    factor: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.part, Disturbance):
            raise ValueError(f"part: expected a disturbance, got {type(self.part).__name__}")
        f = self.factor
        if isinstance(f, bool) or not isinstance(f, int | float) or not np.isfinite(f) or f < 0:
            raise ValueError(f"factor: expected a finite number >= 0, got {f!r}")
        object.__setattr__(self, "factor", float(f))

    @property
    def varies_by_trial(self) -> bool:
        """Whether the part varies from trial to trial."""
        return varies_by_trial(self.part)

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """``factor`` × the part's samples, shape ``(len(times), 6)``."""
        t = as_times(times)
        return self.factor * np.asarray(self.part.realize(t, trial), dtype=np.float64)
