"""Norm-optimal learning on the moments too, only where the attitude loop's authority limits.

With a 6-channel feedforward (:class:`~quadilc.control.controllers.CascadeSettings`'s
``moment_feedforward``: the position loop's acceleration, then angular accelerations added
after the attitude loop's limits) a learner can reach the rotors' moments directly. Learned
everywhere, the moment channels fight the attitude loop and the learning loses monotonicity
after a few trials (measured on the paper preset). :class:`AuthorityMaskedNormOptimalLaw`
lets the moment channels act only in the windows where the last trial's commanded moment
on that axis sat at its largest magnitude (a plateau there is the attitude loop's limit),
widened by ``margin`` s on each side so the learning can prepare a window before it starts;
elsewhere the lifted model gives those channels no effect, and the norm-optimal update
leaves them at zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from quadilc._validate import nonnegative, positive
from quadilc.learning import maps
from quadilc.learning.laws import LawUpdate, LearningStep, NormOptimalLaw, TrialRecord
from quadilc.learning.lifted import LTVModel


def authority_windows(commands: np.ndarray, control_period: float, plateau: float = 0.05,
                      margin: float = 0.2) -> np.ndarray:
    """(N, 3) booleans: where the commanded moment of each axis (``commands[:, 1:4]``, the
    paper's u2, u3, u4) is within ``plateau`` (a fraction) of its largest magnitude over the
    trial, dilated by ``margin`` s on each side. An axis that never moves is never marked."""
    mom = np.abs(np.asarray(commands, dtype=float)[:, 1:4])
    peak = mom.max(axis=0)
    hit = (mom >= (1.0 - plateau) * peak) & (peak > 0.0)
    n = int(round(margin / control_period))
    if n == 0:
        return hit
    out = np.zeros_like(hit)
    for k in np.flatnonzero(hit.any(axis=1)):
        lo, hi = max(0, k - n), min(hit.shape[0], k + n + 1)
        out[lo:hi] |= hit[k]
    return out


@dataclass(frozen=True)
class AuthorityMaskedNormOptimalLaw:
    """:class:`~quadilc.learning.laws.NormOptimalLaw` on a 6-channel feedforward whose
    moment channels (3..5, rad/s²) act only in the attitude loop's authority-limited
    windows (:func:`authority_windows`). On a 3-channel feedforward it is the plain law."""

    base: NormOptimalLaw = field(default_factory=NormOptimalLaw)
    plateau: float = 0.05
    margin: float = 0.2
    name: str = "norm-optimal-moments"

    def __post_init__(self) -> None:
        positive("plateau", self.plateau)
        nonnegative("margin", self.margin)

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        if ff.shape[1] != 6:
            return self.base.update(ff, record, step)
        mask = authority_windows(record.commands, record.control_period, self.plateau,
                                 self.margin)

        def linearize(rec: TrialRecord) -> LTVModel:
            model = step.linearize(rec)
            b = model.b.copy()
            b[:, :, 3:6] *= mask[:, None, :]
            return LTVModel(model.a, b)

        # the base law's update (its step sizing, trust region, memory) on the masked model
        scale = step.gain_scale
        if step.previous is None and self.base.trust is not None:
            # the first step too is sized like the trust region's first: the windows this
            # law learns in are where the rotors are at their limits, where the linearized
            # loop is least valid (a full first step overshot at the full feasible torque)
            scale *= self.base.trust.initial
        out = self.base.update(ff, record, replace(step, linearize=linearize, gain_scale=scale))
        delta = out.feedforward - ff
        delta[:, 3:6] *= mask
        return replace(out, feedforward=ff + delta)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """The position channels' law (the analysis's lifted models have three channels)."""
        return self.base.lifted(pos, vel, record, later)
