"""Signal operations on a trial's time grid: zero-phase Q-filter and relative-degree lead."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from quadilc._validate import positive, positive_int


@dataclass(frozen=True)
class QFilter:
    """Zero-phase low-pass (Butterworth, forward-backward) applied along time.

    Attributes:
        cutoff: Hz. Learning above it is suppressed: that is what keeps a model-free law
            from amplifying what it cannot represent (noise, unmodelled dynamics).
        order: of the Butterworth prototype (doubled by the forward-backward pass).
    """

    cutoff: float
    order: int = 2

    def __post_init__(self) -> None:
        positive("cutoff", self.cutoff)
        positive_int("order", self.order)

    def apply(self, signal: np.ndarray, sample_period: float) -> np.ndarray:
        """Filter ``signal`` (N, ...) along its first axis, sampled every ``sample_period`` s."""
        nyquist = 0.5 / sample_period
        if self.cutoff >= nyquist:
            return signal.copy()
        b, a = _butter(self.order, self.cutoff / nyquist)
        if signal.shape[0] <= 3 * len(a):
            return signal.copy()
        return _filtfilt(b, a, signal)


@functools.lru_cache(maxsize=32)
def _butter(order: int, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital Butterworth low-pass coefficients (b, a), a[0] = 1, at ``cutoff`` (×
    Nyquist), read-only: the analogue prototype's poles, prewarped and mapped by the
    bilinear transform, all ``order`` zeros at z = −1 (as :func:`scipy.signal.butter`).
    Kept: the identification filters its signals a dozen times between trials at one
    cutoff."""
    fs2 = 4.0  # twice the sample rate of the normalised frequency axis (Nyquist = 1)
    warped = fs2 * math.tan(math.pi * cutoff / 2.0)
    poles = -np.exp(1j * np.pi * np.arange(1 - order, order, 2) / (2 * order)) * warped
    digital = (fs2 + poles) / (fs2 - poles)
    gain = warped ** order * np.real(1.0 / np.prod(fs2 - poles))
    b = gain * np.real(np.poly(-np.ones(order)))
    a = np.real(np.poly(digital))
    b.flags.writeable = a.flags.writeable = False
    return b, a


def _filtfilt(b: np.ndarray, a: np.ndarray, signal: np.ndarray) -> np.ndarray:
    """Forward-backward IIR filter along axis 0, as :func:`scipy.signal.filtfilt` with its
    defaults (odd extension by 3·len(a) samples, each pass started in the steady state of
    its first sample). Written here because importing ``scipy.signal`` costs every
    learning process 0.6–0.9 s, more than a converged update (docs/architecture.md
    "Nothing heavy imported on the way"); a test holds it to scipy's to 1e-12."""
    x = np.asarray(signal, dtype=float).reshape(signal.shape[0], -1)
    pad = 3 * len(a)
    ext = np.concatenate((2.0 * x[:1] - x[pad:0:-1], x, 2.0 * x[-1:] - x[-2:-pad - 2:-1]))
    zi = _steady_state(b, a)
    y = _lfilter(b, a, ext, zi[:, None] * ext[:1])
    y = _lfilter(b, a, y[::-1], zi[:, None] * y[-1:])[::-1]
    return y[pad:-pad].reshape(signal.shape)


def _steady_state(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The transposed-direct-form state (order,) of the filter's response to a unit step
    at rest, so a pass starts without a transient."""
    m = len(a) - 1
    companion = np.zeros((m, m))
    companion[0] = -a[1:]
    companion[1:, :-1] = np.eye(m - 1)
    return np.linalg.solve(np.eye(m) - companion.T, b[1:] - a[1:] * b[0])


def _lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, state: np.ndarray) -> np.ndarray:
    """IIR filter along axis 0 of ``x`` (N, channels) from transposed-direct-form
    ``state`` (order, channels): the difference equation Σ a_j y[n−j] = Σ b_j x[n−j] +
    state[n] is a banded lower-triangular system, solved by LAPACK's forward
    substitution (the recursion :func:`scipy.signal.lfilter` runs, its sums taken in
    another order)."""
    rhs = b[0] * x
    for j in range(1, len(b)):
        rhs[j:] += b[j] * x[:-j]
    rhs[:len(a) - 1] += state
    band = np.repeat(a[:, None], x.shape[0], axis=1)
    y, info = lapack.dtbtrs(band, rhs, uplo="L", overwrite_b=1)
    if info != 0:  # a[0] = 1 on the diagonal: never singular
        raise FloatingPointError(f"lfilter: LAPACK dtbtrs info {info}")
    return y


def lead(signal: np.ndarray, samples: int) -> np.ndarray:
    """``signal[k + samples]`` (the last value repeated past the end); shape preserved."""
    if samples <= 0:
        return signal.copy()
    out = np.empty_like(signal)
    out[:-samples] = signal[samples:]
    out[-samples:] = signal[-1]
    return out
