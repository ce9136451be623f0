"""Which clock a trial's repeating disturbance ran on: its offset from a learned profile.

A feedforward learned for a repeating disturbance is indexed by the trial's clock, but the
disturbance runs on its own, and on a vehicle that clock is shifted by an unknown offset
from trial to trial (a gust generator, a rotating payload, a wake that is not synchronized
with the start of the trial). The learning controller keeps its memory on one common clock
(that of the disturbance as first learned) and, every trial, estimates by how much the trial's
clock is offset from it (:func:`estimate_offset`): the disturbance the vehicle shows (from
its measured motion and its commands, :func:`quadilc.learning.rehearsal.disturbance_estimate`)
matched against the profile learned so far, at every shift within a search range, by least
squares. Nothing here reads the simulator's offset.

The estimate counts (:attr:`OffsetEstimate.confident`) only when a common clock is there to
read: the profile explains at least half of the shown disturbance's variation at the best
shift, the best shift lies inside the search range, and it differs from zero by more than
``t`` standard errors of the least-squares fit and by more than a tenth of a period.
Otherwise it says "no shift" (0): no disturbance, a disturbance that does not repeat (a gust
realization), or one that repeats on the trial's own clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadilc._validate import positive
from quadilc.learning.rehearsal import disturbance_estimate
from quadilc.plant.params import QuadrotorParams

#: below this fraction of a control period a shift is not applied: the interpolated
#: read-out would move the feedforward by less than its own sampling resolves
RESOLUTION = 0.1


@dataclass(frozen=True)
class ClockSettings:
    """How a learning controller aligns trials whose disturbance clock is offset.

    Attributes:
        max_offset: the largest offset searched, s (either sign); it must stay below half
            the disturbance's shortest repeating period, or a shift by a whole period looks
            alike.
        window: a trial's offset is re-estimated from everything flown so far every
            ``window`` s, and the feedforward read out shifted by it from then on, s.
        significance: standard errors by which a shift must differ from zero to count.
        explained: the share of the shown disturbance's variation the learned profile must
            explain at the best shift (0 < explained < 1).
    """

    max_offset: float = 0.1
    window: float = 1.0
    significance: float = 3.0
    explained: float = 0.5

    def __post_init__(self) -> None:
        positive("max_offset", self.max_offset)
        positive("window", self.window)
        positive("significance", self.significance)
        if not 0.0 < self.explained < 1.0:
            raise ValueError(f"explained: must be in (0, 1), got {self.explained!r}")


@dataclass(frozen=True)
class OffsetEstimate:
    """A trial's clock offset from the common one.

    Attributes:
        shift: periods (fractional) by which the trial's clock runs ahead of the common
            one: the disturbance at the trial's period k is the profile's at k + shift;
            0 unless ``confident``.
        confident: the tests of the module docstring passed.
        explained: the share of the signal's variation the profile explained at the best
            shift (0 when it could not be matched).
        standard_error: of the best shift, periods (inf when it could not be matched).
    """

    shift: float
    confident: bool
    explained: float = 0.0
    standard_error: float = math.inf

    @staticmethod
    def none() -> OffsetEstimate:
        """No shift, nothing matched."""
        return OffsetEstimate(0.0, False)


def estimate_offset(signal: np.ndarray, profile: np.ndarray, max_shift: int,
                    settings: ClockSettings) -> OffsetEstimate:
    """The shift (periods) at which ``profile`` best matches ``signal``.

    Args:
        signal: (K, C) what the trial showed over its first K periods (any units, the same
            as ``profile``'s; each channel's mean over the window is removed: a constant is
            no clock).
        profile: (N, C) the learned profile on the common clock, N ≥ K.
        max_shift: integer periods searched either side (≥ 1).
        settings: the tests' thresholds.

    Minimizes r(l) = Σ_k ‖s_k − p_{k+l}‖² over the integer shifts |l| ≤ max_shift (the
    same k for every l), then refines by the parabola through the best and its neighbours.
    """
    sig = np.asarray(signal, dtype=float)
    prof = np.asarray(profile, dtype=float)
    if sig.ndim != 2 or prof.ndim != 2 or sig.shape[1] != prof.shape[1]:
        raise ValueError(f"signal: shape {sig.shape} does not match the profile's {prof.shape}")
    k_len, n_len = sig.shape[0], prof.shape[0]
    lo, hi = max_shift, min(k_len, n_len - max_shift)
    if max_shift < 1 or hi - lo < 4 * max_shift or not (np.all(np.isfinite(sig[lo:hi]))
                                                       and np.all(np.isfinite(prof))):
        return OffsetEstimate.none()
    s = sig[lo:hi] - sig[lo:hi].mean(axis=0)
    total = float(np.sum(s * s))
    if total <= 0.0:
        return OffsetEstimate.none()
    lags = np.arange(-max_shift, max_shift + 1)
    r = np.empty(lags.size)
    for i, lag in enumerate(lags):
        p = prof[lo + lag:hi + lag]
        d = s - (p - p.mean(axis=0))
        r[i] = float(np.sum(d * d))
    best = int(np.argmin(r))
    explained = 1.0 - r[best] / total
    if best == 0 or best == lags.size - 1:  # at the edge: the offset may lie beyond
        return OffsetEstimate(0.0, False, explained)
    rm, r0, rp = r[best - 1], r[best], r[best + 1]
    curvature = rm - 2.0 * r0 + rp
    if curvature <= 0.0:
        return OffsetEstimate(0.0, False, explained)
    frac = 0.5 * (rm - rp) / curvature
    shift = float(lags[best] + frac)
    # r(l) ≈ r_min + c/2 (l − l*)², c = curvature: the shift's variance is 2 σ² / c, σ² the
    # residual variance per sample (samples taken as independent: optimistic for a
    # low-passed residual, hence the margin of several standard errors)
    sigma2 = max(r0 - 0.25 * (rm - rp) * frac, 0.0) / max(s.size - 1, 1)
    se = math.sqrt(2.0 * sigma2 / curvature)
    confident = (explained >= settings.explained and abs(shift) > RESOLUTION
                 and abs(shift) > settings.significance * se)
    return OffsetEstimate(shift if confident else 0.0, confident, float(explained), se)


def shifted(series: np.ndarray, shift: float) -> np.ndarray:
    """``series`` (N, C) read ``shift`` periods later: row k is the linear interpolation at
    k + shift (held at the ends); a copy, exact when ``shift`` is 0."""
    x = np.asarray(series, dtype=float)
    if shift == 0.0:
        return x.copy()
    k = np.arange(x.shape[0], dtype=float)
    return np.stack([np.interp(k + shift, k, x[:, c]) for c in range(x.shape[1])], axis=1)


def shown_disturbance(states: np.ndarray, commands: np.ndarray, params: QuadrotorParams,
                      control_period: float) -> np.ndarray:
    """The disturbance the measured motion shows, (K − 1, 6), in N: forces, and moments
    divided by the arm length (the rotor force that would produce them), so that the
    channels weigh alike in :func:`estimate_offset`. The paper model's inversion
    (:func:`~quadilc.learning.rehearsal.disturbance_estimate`) of ``states`` (K, 12) and the
    paper inputs ``commands`` (K, 4) of K periods; its last row (a repeat) is dropped."""
    d = disturbance_estimate(states, commands, params, control_period)[:-1]
    d[:, 3:] /= params.arm_length
    return d
