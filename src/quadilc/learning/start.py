"""A feedforward for the trial's own start: the lifted model's answer to where it began.

A feedforward indexed by the trial's clock learns what repeats; a start that scatters from
trial to trial (the vehicle placed by hand, the hover it takes off from, the trim of a
disturbance met at another phase) is a transient that does not repeat, and the feedback
alone rejects it over its own bandwidth. But it is not noise: the initial state is measured
before the trial's first command, and the lifted model of the loop (:mod:`quadilc.learning.
lifted`, ``z_{k+1} = A_k z_k + B_k Δf_k``) predicts the transient it sets, ``Δy_k = [Φ_k
δz_0]_{:3}`` with ``Φ_k = A_{k−1} ⋯ A_0``. The correction is the norm-optimal feedforward
change for that predicted error (the law's own weights, the same Riccati factorization), so
the trial flies, to first order, as if it had started where the trials it learned from did
on average; what the memory learns is then the error of that mean start, which repeats.

Nothing here learns: the correction is computed afresh from each trial's first measured
state and is not kept in the memory (the learning controller subtracts it from what it
learns, docs/learning.md "A start that scatters").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadilc._validate import positive_int
from quadilc.learning.lifted import LTVModel, NormOptimalSolver, wrapped_angles


@dataclass(frozen=True)
class StartSettings:
    """How a learning controller answers a start that scatters (``[start]``).

    Attributes:
        after: trials learned before the first correction (the mean start needs at least
            one trial, the lifted model one update).
    """

    after: int = 1

    def __post_init__(self) -> None:
        positive_int("after", self.after)


def start_deviation(state: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """``state − mean`` of two 12-states, the Euler angles' difference wrapped to [−π, π)
    (a yaw near ±π scatters across the cut, not by 2π)."""
    d = np.asarray(state, dtype=float) - mean
    d[3:6] = wrapped_angles(d[3:6])
    return d


def free_response(model: LTVModel, deviation: np.ndarray) -> np.ndarray:
    """The positions' deviation (N + 1, 3) m that an initial deviation of the lifted state
    ``deviation`` (n,) sets with no change of the feedforward: ``Δy_k = [Φ_k δz_0]_{:3}``."""
    a = model.a
    z = np.asarray(deviation, dtype=float)
    if z.shape != (a.shape[1],):
        raise ValueError(f"deviation: expected shape {(a.shape[1],)}, got {z.shape}")
    out = np.empty((a.shape[0] + 1, 3))
    out[0] = z[:3]
    for k in range(a.shape[0]):
        z = a[k] @ z
        out[k + 1] = z[:3]
    return out


def start_correction(model: LTVModel, deviation: np.ndarray, regularization: float,
                     smoothness: float) -> np.ndarray:
    """The feedforward change (N, F) that cancels, in the norm-optimal sense on ``model``
    (weights as :class:`~quadilc.learning.lifted.NormOptimalSolver`), the transient an
    initial deviation of the lifted state ``deviation`` (n,) sets: the error it adds is
    ``−Δy``, and the step for that error removes it."""
    solver = NormOptimalSolver.factor(model, regularization, smoothness)
    return solver.step(-free_response(model, deviation))
