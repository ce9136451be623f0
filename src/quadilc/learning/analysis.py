"""The paper's stability section made numerical: convergence figures of a learning law.

In lifted form ``e_{j+1} = (I − P L) e_j`` for ``u_{j+1} = Q(u_j + L e_j)`` with Q = I, and in
general the update map of the input is ``Q (I − L P)``. Its spectral radius < 1 is the
paper's (asymptotic) condition; its 2-norm < 1 is the condition for monotone convergence in
the 2-norm, which is what a user watching trial-by-trial RMSE needs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

from quadilc.learning.controller import LearningController
from quadilc.learning.laws import TrialRecord
from quadilc.learning.lifted import LTVModel, linearize_closed_loop
from quadilc.plant.dynamics import paper_plant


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

#: Vehicles that differ from the controller's model, for :func:`analyze_learning`: (label,
#: mass scale, inertia scale) of the true plant relative to the model.
MODEL_ERRORS: tuple[tuple[str, float, float], ...] = (
    ("mass -20 %", 0.8, 1.0), ("mass +20 %", 1.2, 1.0),
    ("inertia -20 %", 1.0, 0.8), ("inertia +20 %", 1.0, 1.2))


@dataclass(frozen=True)
class LawAnalysis:
    """Convergence figures of one learning law over the first ``window`` samples.

    Attributes:
        figures: of the update map on the nominal loop (the law's own model is the plant).
        error_norm: ||I − P L||_2 of the error map on reachable errors (laws without a
            Q-filter), else nan.
        robust: per model error (:data:`MODEL_ERRORS`), the figures of the same update
            (computed on the nominal model) applied to the loop flown with that vehicle.
    """

    controller: str
    law: str
    window: int
    figures: Convergence
    error_norm: float
    note: str = ""
    robust: tuple[tuple[str, Convergence], ...] = ()

    @property
    def worst(self) -> Convergence | None:
        """The model error with the largest update-map norm (None without any)."""
        return max((c for _, c in self.robust), key=lambda c: c.norm, default=None)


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


def _figures(t: np.ndarray) -> Convergence:
    return Convergence(float(np.max(np.abs(np.linalg.eigvals(t)))), float(np.linalg.norm(t, 2)))


def analyze_learning(controller: LearningController, record: TrialRecord, window: int,
                     model_errors: tuple[tuple[str, float, float], ...] = MODEL_ERRORS
                     ) -> LawAnalysis:
    """Convergence figures of ``controller``'s law on the closed loop of ``record``.

    The law is formed on the controller's nominal model, as it learns; its update map is
    evaluated on that loop and on the loops flown by each vehicle of ``model_errors`` (the
    true plant's mass and inertia scaled; the controller unchanged), whose lifted models are
    linearized along the same record.
    """
    model = controller.linearize(record)
    pos, vel = lifted_responses(model, window)
    law = controller.law.lifted(pos, vel, record)
    t = law.update_map(pos, vel)
    figs = _figures(t)
    note = law.note
    robust = []
    fb = controller.feedback
    if not getattr(fb.bundle, "output", 0):  # an identified inner loop has no such scaling
        for label, mass, inertia in model_errors:
            true = replace(fb.model.scaled(mass=mass, inertia=inertia), motor_time_constant=0.0)
            lin = linearize_closed_loop(fb, record.states, record.controller_states,
                                        record.feedforward, plant=paper_plant(true))
            pos_t, vel_t = lifted_responses(lin, window)
            robust.append((label, _figures(law.update_map(pos_t, vel_t))))
    error_norm = float("nan")
    if getattr(controller.law, "qfilter", None) is None:
        # without a Q-filter the error obeys e⁺ = (I − P L) e, with P L = I − (update map)
        # restricted to what P reaches: ||P T P⁺|| is its norm on reachable errors
        error_norm = float(np.linalg.norm(pos @ t @ np.linalg.pinv(pos, rcond=1e-10), 2))
    return LawAnalysis(controller.name, controller.law.name, pos.shape[1] // 3, figs,
                       error_norm, note, tuple(robust))
