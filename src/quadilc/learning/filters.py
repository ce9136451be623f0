"""Signal operations on a trial's time grid: zero-phase Q-filter and relative-degree lead."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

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
        """Filter ``signal`` (N, channels) sampled every ``sample_period`` s."""
        # scipy.signal (with scipy.stats) costs about a second to import: every CLI command
        # imports this module, few filter
        from scipy.signal import filtfilt

        nyquist = 0.5 / sample_period
        if self.cutoff >= nyquist:
            return signal.copy()
        b, a = _butter(self.order, self.cutoff / nyquist)
        if signal.shape[0] <= 3 * max(len(a), len(b)):
            return signal.copy()
        return filtfilt(b, a, signal, axis=0)


@functools.lru_cache(maxsize=32)
def _butter(order: int, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Butterworth coefficients (b, a) at ``cutoff`` (× Nyquist), read-only. Kept: the
    identification filters its signals a dozen times between trials at one cutoff, and
    scipy designs the filter anew each call (about 0.6 ms, a fifth of a converged update)."""
    from scipy.signal import butter

    b, a = butter(order, cutoff)
    b.flags.writeable = a.flags.writeable = False
    return b, a


def lead(signal: np.ndarray, samples: int) -> np.ndarray:
    """``signal[k + samples]`` (the last value repeated past the end); shape preserved."""
    if samples <= 0:
        return signal.copy()
    out = np.empty_like(signal)
    out[:-samples] = signal[samples:]
    out[-samples:] = signal[-1]
    return out
