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

from dataclasses import dataclass, field

import numpy as np

from quadilc._validate import nonnegative, positive
from quadilc.learning import maps
from quadilc.learning.laws import LawMemory, LawUpdate, LearningStep, NormOptimalLaw, TrialRecord
from quadilc.learning.lifted import LTVModel, norm_optimal_step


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
        model = step.linearize(record)
        mask = authority_windows(record.commands, record.control_period, self.plateau,
                                 self.margin)
        b = model.b.copy()
        b[:, :, 3:6] *= mask[:, None, :]
        masked = LTVModel(model.a, b)
        gain = 1.0 if step.previous is None else self.base.later_gain
        delta = step.gain_scale * gain * norm_optimal_step(
            masked, record.error, self.base.regularization, self.base.smoothness)
        delta[:, 3:6] *= mask
        return LawUpdate(ff + delta, LawMemory(masked, step.memory.estimate))

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """The position channels' law (the analysis's lifted models have three channels)."""
        return self.base.lifted(pos, vel, record, later)
