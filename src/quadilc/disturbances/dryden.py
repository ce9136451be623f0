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


#: What :func:`_gust_kernel` writes: the wind itself (n, 3); the force (n, 6); the force added
#: to what ``out`` holds (n, 6).
_WIND, _FORCE, _ADD_FORCE = 0, 1, 2


@numba.njit(cache=True)
def _gust_kernel(normals, sigma, a, b, mean, scale, out, mode):  # type: ignore[no-untyped-def]
    """Run ``w[k+1] = a[k] w[k] + b[k] n[k+1]`` from ``w[0] = sigma n[0]`` and write it.

    ``normals`` (n, 3) standard normals; ``a``, ``b`` (n − 1,) the exact discretization, or
    (1,) on a uniform grid (one coefficient for every step). ``mode`` _WIND writes ``w`` into
    ``out`` (n, 3); _FORCE writes ``scale (w + mean)`` into ``out[:, :3]`` (n, 6; torques left
    as they are); _ADD_FORCE adds it to ``out[:, :3]`` and adds 0.0 to the torques. One pass,
    no temporaries: the same products and sums, in the same order, as the numpy expressions
    ``-drag * (w + mean_wind)`` and ``total += sample`` this replaces, so the realizations are
    unchanged bit for bit.
    """
    n = normals.shape[0]
    uniform = a.shape[0] == 1
    w0 = sigma * normals[0, 0]
    w1 = sigma * normals[0, 1]
    w2 = sigma * normals[0, 2]
    for k in range(n):
        if k > 0:
            c = 0 if uniform else k - 1
            ak, bk = a[c], b[c]
            w0 = ak * w0 + bk * normals[k, 0]
            w1 = ak * w1 + bk * normals[k, 1]
            w2 = ak * w2 + bk * normals[k, 2]
        if mode == _WIND:
            out[k, 0] = w0
            out[k, 1] = w1
            out[k, 2] = w2
        elif mode == _FORCE:
            out[k, 0] = scale * (w0 + mean[0])
            out[k, 1] = scale * (w1 + mean[1])
            out[k, 2] = scale * (w2 + mean[2])
        else:
            out[k, 0] += scale * (w0 + mean[0])
            out[k, 1] += scale * (w1 + mean[1])
            out[k, 2] += scale * (w2 + mean[2])
            for j in range(3, out.shape[1]):
                out[k, j] += 0.0  # the zero torques of the sample (turns a -0.0 into 0.0)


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
    def varies_by_trial(self) -> bool:
        """A gust is drawn per trial unless ``repeat``."""
        return not self.repeat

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
        out = np.empty((t.size, 3), dtype=np.float64)
        self._run(t, as_trial(trial), out, _WIND)
        return out

    def realize(self, times: npt.ArrayLike, trial: int = 0) -> FloatArray:
        """Force disturbance at ``times`` (s): shape (len(times), 6), N, torques zero."""
        t = as_times(times)
        out = np.zeros((t.size, N_CHANNELS), dtype=np.float64)
        self._run(t, as_trial(trial), out, _FORCE)
        return out

    def add_to(self, times: FloatArray, trial: int, out: FloatArray) -> None:
        """``out += realize(times, trial)`` without building the sample (``times`` already
        validated, float64; ``out`` (len(times), 6) float64, C-contiguous)."""
        self._run(times, as_trial(trial), out, _ADD_FORCE)

    def _run(self, t: FloatArray, trial: int, out: FloatArray, mode: int) -> None:
        n = t.size
        if n == 0:
            return
        normals = make_rng(self.seed, trial, self.repeat).standard_normal((n, 3))
        sigma = self.intensity
        dt = np.diff(t)
        if dt.size and np.ptp(dt) <= _UNIFORM_RTOL * float(np.max(dt)):
            # Uniform grid: one step for all samples, so the coefficients are exactly equal
            # (and computed once).
            dt = np.full(1, (t[-1] - t[0]) / dt.size)
        elif not dt.size:
            dt = np.ones(1)  # one sample: no step (the coefficients are not read)
        ratio = dt / self.time_constant
        a = np.exp(-ratio)
        # 1 - a**2 via expm1 keeps precision when dt << T (a close to 1).
        b = sigma * np.sqrt(-np.expm1(-2.0 * ratio))
        _gust_kernel(normals, sigma, a, b, np.asarray(self.mean_wind, dtype=np.float64),
                     -self.drag, out, mode)
