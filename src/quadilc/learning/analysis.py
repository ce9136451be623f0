"""The paper's stability section made numerical: convergence figures of a learning law.

In lifted form ``e_{j+1} = (I − P L) e_j`` for ``u_{j+1} = Q(u_j + L e_j)`` with Q = I, and in
general the update map of the input is ``Q (I − L P)``. Its spectral radius < 1 is the
paper's (asymptotic) condition; its 2-norm < 1 is the condition for monotone convergence in
the 2-norm, which is what a user watching trial-by-trial RMSE needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Convergence:
    spectral_radius: float
    norm: float  # ||Q (I − L P)||_2

    @property
    def monotone(self) -> bool:
        return self.norm < 1.0

    @property
    def asymptotic(self) -> bool:
        return self.spectral_radius < 1.0


def convergence(p: np.ndarray, learning: np.ndarray, qfilter: np.ndarray | None = None
                ) -> Convergence:
    """Figures of ``Q (I − L P)`` for lifted plant ``p`` (n × m) and learning matrix (m × n)."""
    m = learning.shape[0]
    q = np.eye(m) if qfilter is None else qfilter
    t = q @ (np.eye(m) - learning @ p)
    return Convergence(float(np.max(np.abs(np.linalg.eigvals(t)))),
                       float(np.linalg.norm(t, 2)))


def norm_optimal_learning_matrix(p: np.ndarray, regularization: float) -> np.ndarray:
    """``L = (PᵀP + λI)⁻¹ Pᵀ``, the norm-optimal law's learning matrix (small problems)."""
    return np.linalg.solve(p.T @ p + regularization * np.eye(p.shape[1]), p.T)


def iterate(p: np.ndarray, learning: np.ndarray, reference: np.ndarray, trials: int,
            qfilter: np.ndarray | None = None) -> np.ndarray:
    """Error norms ‖e_j‖ of ``trials`` trials of the linear lifted plant from u = 0."""
    q = np.eye(p.shape[1]) if qfilter is None else qfilter
    u = np.zeros(p.shape[1])
    norms = []
    for _ in range(trials):
        e = reference - p @ u
        norms.append(float(np.linalg.norm(e)))
        u = q @ (u + learning @ e)
    return np.array(norms)
