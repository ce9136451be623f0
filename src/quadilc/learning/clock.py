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
read: at the best shift the profile misses the shown disturbance by at most half as much
(squared) as the profile averaged over every shift searched does (the prediction with the
offset unknown), the best shift lies inside the search range, and it differs from zero by more than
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

#: the ways a learning controller keeps its feedforward across offsets (ClockSettings.memory)
MEMORIES = ("shifted", "split")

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
        first: the first estimate is made after ``first`` s of the trial, the next ones
            after twice as long each time up to ``window``, then every ``window`` s; each
            from everything flown so far, the feedforward read shifted by it from then on.
            Early, because until the trial's offset is known the feedforward is read on
            the wrong clock (and a late switch is a step in it), s.
        window: the longest interval between estimates, s.
        significance: standard errors by which a shift must differ from zero to count.
        explained: the share of the miss of the profile averaged over all shifts that the
            best shift must remove (0 < explained < 1).
        memory: how the feedforward is kept across offsets. "shifted": one memory on the
            common clock, read shifted by the trial's offset. "split": two parts on the
            trial's clock, ``A(k) + σ C(k)`` with σ the trial's offset in units of
            ``max_offset`` (:func:`split_step`): ``A`` what every trial needs, ``C`` how
            what it needs changes with the offset, whether it repeats on the disturbance's
            clock or is the trial-clock start transient the offset sets (docs/learning.md).
    """

    max_offset: float = 0.1
    first: float = 0.05
    window: float = 1.0
    significance: float = 3.0
    explained: float = 0.5
    memory: str = "shifted"

    def __post_init__(self) -> None:
        positive("max_offset", self.max_offset)
        positive("window", self.window)
        positive("first", self.first)
        positive("significance", self.significance)
        if not 0.0 < self.explained < 1.0:
            raise ValueError(f"explained: must be in (0, 1), got {self.explained!r}")
        if self.memory not in MEMORIES:
            raise ValueError(f"memory: expected one of {', '.join(MEMORIES)}, got "
                             f"{self.memory!r}")


@dataclass(frozen=True)
class OffsetEstimate:
    """A trial's clock offset from the common one.

    Attributes:
        shift: periods (fractional) by which the trial's clock runs ahead of the common
            one: the disturbance at the trial's period k is the profile's at k + shift;
            0 unless ``confident``.
        confident: the tests of the module docstring passed.
        explained: the share of the miss of the shift-averaged profile removed at the best
            shift (0 when it could not be matched).
        standard_error: of the best shift, periods (inf when it could not be matched).
        nuisance: the multiple of the nuisance fitted at the best integer shift (0 without).
    """

    shift: float
    confident: bool
    explained: float = 0.0
    standard_error: float = math.inf
    nuisance: float = 0.0

    @staticmethod
    def none() -> OffsetEstimate:
        """No shift, nothing matched."""
        return OffsetEstimate(0.0, False)


def estimate_offset(signal: np.ndarray, profile: np.ndarray, max_shift: int,
                    settings: ClockSettings, nuisance: np.ndarray | None = None
                    ) -> OffsetEstimate:
    """The shift (periods) at which ``profile`` best matches ``signal``.

    Args:
        signal: (K, C) what the trial showed over its first K periods (any units, the same
            as ``profile``'s).
        profile: (N, C) the learned profile on the common clock, N ≥ K.
        max_shift: integer periods searched either side (≥ 1).
        settings: the tests' thresholds.
        nuisance: (K, C) a direction the signal may hold an unknown multiple of besides
            the profile (the rotors' wrench, for a thrust that drifts): fitted out at every
            shift by least squares; None: none.

    Minimizes r(l) = Σ_k ‖s_k − p_{k+l}‖² over the integer shifts |l| ≤ max_shift (the
    same k for every l), then refines by the parabola through the best and its neighbours.
    """
    sig = np.asarray(signal, dtype=float)
    prof = np.asarray(profile, dtype=float)
    if sig.ndim != 2 or prof.ndim != 2 or sig.shape[1] != prof.shape[1]:
        raise ValueError(f"signal: shape {sig.shape} does not match the profile's {prof.shape}")
    k_len, n_len = sig.shape[0], prof.shape[0]
    hi = min(k_len, n_len)
    if max_shift < 1 or hi < 3 or not (np.all(np.isfinite(sig[:hi]))
                                       and np.all(np.isfinite(prof))):
        return OffsetEstimate.none()
    # the profile held at its ends beyond them (the first periods are matched at every shift)
    prof = np.pad(prof, ((max_shift, max_shift), (0, 0)), mode="edge")
    s = sig[:hi]
    w = None if nuisance is None else np.asarray(nuisance, dtype=float)[:hi]
    ww = 0.0 if w is None else float(np.sum(w * w))

    def miss(d: np.ndarray) -> tuple[float, float]:
        """Σ‖d − θ w‖² at the least-squares θ, and θ."""
        dd = float(np.sum(d * d))
        if w is None or not ww > 0.0:
            return dd, 0.0
        theta = float(np.sum(d * w)) / ww
        return max(dd - theta * theta * ww, 0.0), theta

    lags = np.arange(-max_shift, max_shift + 1)
    r = np.empty(lags.size)
    scales = np.empty(lags.size)
    mean = np.zeros_like(s)
    for i, lag in enumerate(lags):
        p = prof[max_shift + lag:max_shift + hi + lag]
        mean += p
        r[i], scales[i] = miss(s - p)
    # what a clock must explain: the miss of the profile averaged over every shift searched
    # (the prediction with the offset unknown); over a short window the level is most of
    # what tells the phase, so it is matched too
    total = miss(s - mean / lags.size)[0]
    if total <= 0.0:
        return OffsetEstimate.none()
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
    return OffsetEstimate(shift if confident else 0.0, confident, float(explained), se,
                          float(scales[best]))


def schedule(settings: ClockSettings, control_period: float, steps: int) -> tuple[int, ...]:
    """The periods (ascending, within 1 .. steps − 1) after which a trial's offset is
    re-estimated (:attr:`ClockSettings.first`)."""
    every = max(1, int(round(settings.window / control_period)))
    k = max(1, int(round(settings.first / control_period)))
    out = []
    while k < steps:
        out.append(k)
        k = min(2 * k, k + every)
    return tuple(out)


def shifted(series: np.ndarray, shift: float) -> np.ndarray:
    """``series`` (N, C) read ``shift`` periods later: row k is the linear interpolation at
    k + shift (held at the ends); a copy, exact when ``shift`` is 0."""
    x = np.asarray(series, dtype=float)
    if shift == 0.0:
        return x.copy()
    k = np.arange(x.shape[0], dtype=float)
    return np.stack([np.interp(k + shift, k, x[:, c]) for c in range(x.shape[1])], axis=1)


def shown_disturbance(states: np.ndarray, commands: np.ndarray, params: QuadrotorParams,
                      control_period: float) -> tuple[np.ndarray, np.ndarray]:
    """The disturbance the measured motion shows and the rotors' own wrench, each
    (K − 1, 6), in N: forces, and moments divided by the arm length (the rotor force that
    would produce them), so that the channels weigh alike in :func:`estimate_offset`.

    The paper model's inversion (:func:`~quadilc.learning.rehearsal.disturbance_estimate`)
    of ``states`` (K, 12) and the paper inputs ``commands`` (K, 4) of K periods, its last
    row (a repeat) dropped. A vehicle whose thrust is not the model's (a sagging battery)
    shows, besides the disturbance, that fraction of the rotors' wrench: the second array,
    the nuisance :func:`estimate_offset` fits out.
    """
    d = disturbance_estimate(states, commands, params, control_period)[:-1]
    wrench = d - disturbance_estimate(states, np.zeros_like(commands), params,
                                      control_period)[:-1]
    d[:, 3:] /= params.arm_length
    wrench[:, 3:] /= params.arm_length
    return d, wrench


def split_step(offsets: np.ndarray, offset: float, prior: float = 1.0) -> tuple[float, float]:
    """How a learning step taken at ``offset`` is shared between the two parts of a split
    memory ``A + σ C`` (σ, the offsets, in units of the largest searched): the weights
    ``(w_A, w_C)`` with ``w_A + σ w_C = 1``, so that the read-out at ``offset`` moves by the
    whole step, the least-squares split given the offsets ``offsets`` (1-D) of the trials
    learned before.

    The step is the change the law wants for this trial's σ; with the information matrix
    ``I = Σ φ_i φ_iᵀ + diag(0, prior)`` of the regressors ``φ = (1, σ)`` seen so far, the
    minimum-norm split in the metric ``I`` (``w = I⁻¹ φ / φᵀ I⁻¹ φ``) puts a step taken at
    the offsets' mean into ``A`` alone, and one taken a standard deviation away half into
    ``A``, half into ``C``: only offsets that differ tell the two apart. ``prior`` (> 0)
    keeps ``C`` at zero until some have.
    """
    sig = np.asarray(offsets, dtype=float).reshape(-1)
    info = np.array([[float(sig.size), float(sig.sum())],
                     [float(sig.sum()), float(sig @ sig) + prior]])
    info[0, 0] += 1e-9  # no trial yet: the first step goes to A (its σ is 0 by definition)
    phi = np.array([1.0, float(offset)])
    w = np.linalg.solve(info, phi)
    w /= float(phi @ w)
    return float(w[0]), float(w[1])
