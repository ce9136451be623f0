"""Learning laws as matrices on a window of the lifted model (for the convergence analysis).

On a window of ``w`` samples the lifted model maps the feedforward changes Δf_j
(j = 0..w−1, x y z interleaved) to positions and velocities at instants 1..w; a linear law
``u⁺ = Q(u + L_e e + L_v ė)`` is then the matrix ``Q (I − L_e P − L_v P_v)``. These are the
pieces each law assembles in its ``update_map``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadilc.learning.filters import QFilter


def shift(w: int, lead_samples: int) -> np.ndarray:
    """Maps errors at instants 1..w to inputs 0..w−1 reading instant k + lead (clipped)."""
    s = np.zeros((w, w))
    for k in range(w):
        s[k, min(max(k + lead_samples - 1, 0), w - 1)] = 1.0
    return np.kron(s, np.eye(3))


def qfilter_matrix(q: QFilter | None, w: int, dt: float) -> np.ndarray:
    """The zero-phase Q-filter on w samples of 3 channels as a (3w × 3w) matrix."""
    if q is None:
        return np.eye(3 * w)
    return np.kron(q.apply(np.eye(w), dt), np.eye(3))


def norm_optimal_matrix(p: np.ndarray, regularization: float, smoothness: float
                        ) -> np.ndarray:
    """The norm-optimal learning matrix ``(PᵀP + λI + μDᵀD)⁻¹Pᵀ`` (D: first differences)."""
    m = p.shape[1]
    d1 = np.eye(m // 3) - np.eye(m // 3, k=-1)
    d = np.kron(d1, np.eye(3))
    return np.linalg.solve(p.T @ p + regularization * np.eye(m) + smoothness * d.T @ d, p.T)


@dataclass(frozen=True)
class LiftedLaw:
    """A learning law on a window: ``u⁺ = Q (u + L_e e + L_v ė)`` as matrices (3w × 3w).

    ``L_e``, ``L_v`` are what the law computes from its own model (a model-based law) or
    gains (a model-free one); :meth:`update_map` applies them to any lifted plant, e.g. the
    loop flown with the wrong model.
    """

    q: np.ndarray
    le: np.ndarray
    lv: np.ndarray
    note: str = ""

    def update_map(self, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """``Q (I − L_e P − L_v P_v)`` on the plant with lifted maps ``pos``, ``vel``."""
        return self.q @ (np.eye(pos.shape[1]) - self.le @ pos - self.lv @ vel)


def pd_law(w: int, le: np.ndarray, lv: np.ndarray, q: QFilter | None, dt: float,
           note: str = "") -> LiftedLaw:
    """A PD-type law's lifted form."""
    return LiftedLaw(qfilter_matrix(q, w, dt), le, lv, note)
