"""Dryden-type wind turbulence turned into a world-frame force disturbance.

Model
-----
Each of the three world-frame wind components ``w = [wx, wy, wz]`` (m/s) is a stationary
Gauss-Markov (Ornstein-Uhlenbeck) process: white noise through the first-order Dryden shaping
filter ``H(s) = sigma * sqrt(2 T) / (1 + T s)`` with time constant ``T = L / V`` (length scale
over airspeed), i.e. variance ``sigma**2`` and autocorrelation ``exp(-|tau| / T)``. This is the
Dryden longitudinal form applied to all three axes; the MIL-F-8785C lateral and vertical spectra
are second order, which we do not model.

The filter is discretized *exactly* on the given grid (no Euler error, any step size)::

    w[0]   ~ N(0, sigma**2)                                   (stationary start)
    w[k+1] = a_k w[k] + sigma * sqrt(1 - a_k**2) n_k,  a_k = exp(-(t[k+1] - t[k]) / T)

with independent standard normals ``n_k``; the realization is stationary from the first sample.

Force
-----
With the vehicle velocity neglected, the linear drag force of the air on the vehicle is
``F = drag * (w + mean_wind)`` (N). The plant adds ``-d/m``, so a wind pushing the vehicle
towards +x must give a negative ``d_x``::

    d[:, 0:3] = -drag * (mean_wind + w)      d[:, 3:6] = 0   (no torque)
"""

import math
from dataclasses import KW_ONLY, dataclass

import numba
import numpy as np
import numpy.typing as npt

from quadilc.disturbances.base import (
    N_CHANNELS,
    FloatArray,
    as_flag,
    as_scalar,
    as_seed,
    as_times,
    as_trial,
    as_vector,
    make_rng,
)

__all__ = ["DrydenGust"]

# Relative spread of the grid steps below which the grid counts as uniform and one step is used
# for every sample, so the coefficients are exactly equal (linspace/arange grids vary at ~1e-16
# relative).
_UNIFORM_RTOL = 1e-9


@numba.njit(cache=True)
def _ar1_kernel(w0, a, b, noise, out):  # type: ignore[no-untyped-def]
    for j in range(w0.shape[0]):
        out[0, j] = w0[j]
    for k in range(a.shape[0]):
        for j in range(w0.shape[0]):
            out[k + 1, j] = a[k] * out[k, j] + b[k] * noise[k, j]


def _ar1(w0: FloatArray, a: FloatArray, b: FloatArray, noise: FloatArray) -> FloatArray:
    """Run ``w[k+1] = a[k] w[k] + b[k] noise[k]`` from ``w[0] = w0``.

    Shapes: ``w0`` (3,), ``a`` and ``b`` (n-1,), ``noise`` (n-1, 3); returns (n, 3). Compiled:
    the same products and sums, in the same order, as the IIR filter that ran here before
    (``a w`` plus ``b noise``, so the realizations are unchanged bit for bit) at a tenth of
    its cost on the simulator's (2 N S + 1)-sample grids.
    """
    out = np.empty((a.size + 1, w0.size), dtype=np.float64)
    _ar1_kernel(np.ascontiguousarray(w0, dtype=np.float64), np.ascontiguousarray(a),
                np.ascontiguousarray(b), np.ascontiguousarray(noise), out)
    return out


@dataclass(frozen=True)
class DrydenGust:
    """Stationary Dryden-type turbulence (plus optional mean wind) as a drag-force disturbance.

    ``realize(times, trial)`` returns ``(len(times), 6)`` float64 with
    ``d[:, :3] = -drag * (mean_wind + w)`` in N (world frame) and zero torques, where ``w`` is
    the turbulent wind of :meth:`wind`. The sign follows the plant convention (``d`` enters as
    ``-d/m``): a wind blowing towards +x pushes the vehicle towards +x.

    Attributes:
        intensity: ``sigma``, standard deviation of each turbulent wind component, m/s, >= 0.
        seed: non-negative integer; the generator is ``default_rng([seed, trial])``, or
            ``default_rng(seed)`` when ``repeat`` (keyword-only).
        length_scale: turbulence scale length ``L``, m, > 0.
        airspeed: ``V``, m/s, > 0; only sets the time constant ``T = L / V`` (a hovering
            vehicle has no airspeed, so this is a modelling choice, not the vehicle speed).
        drag: linear drag coefficient per axis, N/(m/s), >= 0.
        repeat: if True the same gust realization is used in every trial.
        mean_wind: steady wind, 3 values in m/s (world frame); stored as a tuple.
    """

    intensity: float
    _: KW_ONLY
    seed: int
    length_scale: float = 50.0
    airspeed: float = 5.0
    drag: float = 0.3
    repeat: bool = False
    mean_wind: npt.ArrayLike = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "intensity", as_scalar("intensity", self.intensity, nonnegative=True)
        )
        object.__setattr__(self, "seed", as_seed("seed", self.seed))
        object.__setattr__(
            self, "length_scale", as_scalar("length_scale", self.length_scale, positive=True)
        )
        object.__setattr__(self, "airspeed", as_scalar("airspeed", self.airspeed, positive=True))
        object.__setattr__(self, "drag", as_scalar("drag", self.drag, nonnegative=True))
        object.__setattr__(self, "repeat", as_flag("repeat", self.repeat))
        object.__setattr__(self, "mean_wind", as_vector("mean_wind", self.mean_wind, 3))

    @property
    def time_constant(self) -> float:
        """Correlation time ``T = length_scale / airspeed`` in s."""
        return self.length_scale / self.airspeed

    def lag_correlation(self, dt: float) -> float:
        """Theoretical autocorrelation of the turbulence at lag ``dt`` s: ``exp(-|dt| / T)``."""
        return math.exp(-abs(dt) / self.time_constant)

    def wind(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Turbulent wind velocity (without ``mean_wind``) at ``times`` (s): (len(times), 3), m/s.

        Draws ``n`` rows of 3 standard normals in order (row 0 starts the process), so on a
        grid that extends another one the common samples agree up to rounding.
        """
        t = as_times(times)
        k = as_trial(trial)
        n = t.size
        if n == 0:
            return np.zeros((0, 3), dtype=np.float64)
        normals = make_rng(self.seed, k, self.repeat).standard_normal((n, 3))
        sigma = self.intensity
        dt = np.diff(t)
        if dt.size and np.ptp(dt) <= _UNIFORM_RTOL * float(np.max(dt)):
            # Uniform grid: use one step for all samples so the coefficients are exactly equal.
            dt = np.full(dt.size, (t[-1] - t[0]) / dt.size)
        ratio = dt / self.time_constant
        a = np.exp(-ratio)
        # 1 - a**2 via expm1 keeps precision when dt << T (a close to 1).
        b = sigma * np.sqrt(-np.expm1(-2.0 * ratio))
        return _ar1(sigma * normals[0], a, b, normals[1:])

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Force disturbance at ``times`` (s): shape (len(times), 6), N, torques zero."""
        w = self.wind(times, trial) + np.asarray(self.mean_wind, dtype=np.float64)[None, :]
        out = np.zeros((w.shape[0], N_CHANNELS), dtype=np.float64)
        out[:, :3] = -self.drag * w
        return out
