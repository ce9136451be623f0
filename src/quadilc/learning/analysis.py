"""The paper's stability section made numerical: convergence figures of a learning law.

In lifted form ``e_{j+1} = (I − P L) e_j`` for ``u_{j+1} = Q(u_j + L e_j)`` with Q = I, and in
general the update map of the input is ``Q (I − L P)``. Its spectral radius < 1 is the
paper's (asymptotic) condition; its 2-norm < 1 is the condition for monotone convergence in
the 2-norm, which is what a user watching trial-by-trial RMSE needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from quadilc.learning.controller import LearningController
from quadilc.learning.laws import TrialRecord
from quadilc.learning.lifted import LTVModel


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


# ---- the analysis of a registered learning controller on the closed loop it flies

@dataclass(frozen=True)
class LawAnalysis:
    """Convergence figures of one learning law over the first ``window`` samples."""

    controller: str
    law: str
    window: int
    figures: Convergence
    error_norm: float  # ||I − P L||_2 of the error map (laws without a Q-filter), else nan
    note: str = ""


def lifted_responses(model: LTVModel, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity lifted maps (3w × 3w) of the first ``window`` steps of ``model``.

    Columns: feedforward Δf_j (j = 0..w−1, x y z interleaved); rows: instants 1..w.
    """
    w = min(window, model.steps)
    pos, vel = _impulse_responses(model.a[:w], model.b[:w])
    return pos, vel


@numba.njit(cache=True)
def _impulse_responses(a, b):  # type: ignore[no-untyped-def]
    w = a.shape[0]
    pos = np.zeros((3 * w, 3 * w))
    vel = np.zeros((3 * w, 3 * w))
    for j in range(w):
        for c in range(3):
            z = b[j][:, c].copy()
            for k in range(j + 1, w + 1):
                for i in range(3):
                    pos[3 * (k - 1) + i, 3 * j + c] = z[i]
                    vel[3 * (k - 1) + i, 3 * j + c] = z[6 + i]
                if k < w:
                    z = a[k] @ z
    return pos, vel


def analyze_learning(controller: LearningController, record: TrialRecord, window: int
                     ) -> LawAnalysis:
    """Convergence figures of ``controller``'s law on the closed loop of ``record``."""
    model = controller.linearize(record)
    pos, vel = lifted_responses(model, window)
    t, note = controller.law.update_map(pos, vel, record)
    eig = np.linalg.eigvals(t)
    figs = Convergence(float(np.max(np.abs(eig))), float(np.linalg.norm(t, 2)))
    error_norm = float("nan")
    if getattr(controller.law, "qfilter", None) is None:
        # without a Q-filter the error obeys e⁺ = (I − P L) e, with P L = I − (update map)
        # restricted to what P reaches: ||P T P⁺|| is its norm on reachable errors
        error_norm = float(np.linalg.norm(pos @ t @ np.linalg.pinv(pos, rcond=1e-10), 2))
    return LawAnalysis(controller.name, controller.law.name, pos.shape[1] // 3, figs,
                       error_norm, note)
