"""Constraint-aware norm-optimal learning: the update is a QP over the whole trial.

Schoellig, Mueller & D'Andrea (2012) pose the learning step as a constrained optimisation
over the trial instead of clipping the learned signal afterwards. Here the change of the
feedforward is expanded in hat functions (knots every ``knot_spacing`` s, so the learned
signal is piecewise linear and its limits need checking only at the knots), the lifted
model of the flown closed loop (:mod:`quadilc.learning.lifted`) maps each basis function to
the change it makes in position and attitude, and OSQP solves

    min ‖e − P_y B c‖² + λ ‖B c‖² + μ ‖D B c‖²
    s.t. |f + B c| ≤ f_max                (learned acceleration, per axis, at the knots)
         |φ + P_φ B c|, |θ + P_θ B c| ≤ tilt_max   (predicted attitude, along the trial)

The ``clip`` twin solves the same problem without the constraints and clips the result,
which is what a law that ignores the limits does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from scipy import sparse

from quadilc._validate import positive, vector
from quadilc.learning.laws import LawMemory, LawUpdate, LearningStep, TrialRecord
from quadilc.learning.lifted import LTVModel
from quadilc.learning.maps import LiftedLaw


@numba.njit(cache=True)
def _basis_responses(a, b, knots, width):  # type: ignore[no-untyped-def]
    """Position (N+1, 3) and roll/pitch (N+1, 2) responses to each hat function and axis."""
    n_steps, n = a.shape[0], a.shape[1]
    m = knots.shape[0]
    out = np.zeros((3 * m, n_steps + 1, 5))
    for j in range(m):
        lo = max(0, knots[j] - width)
        hi = min(n_steps, knots[j] + width + 1)
        for c in range(3):
            z = np.zeros(n)
            for k in range(lo, n_steps):
                w = 0.0
                if k < hi:
                    w = max(0.0, 1.0 - abs(k - knots[j]) / width)
                z = a[k] @ z + b[k][:, c] * w
                out[3 * j + c, k + 1, 0:3] = z[0:3]
                out[3 * j + c, k + 1, 3] = z[3]
                out[3 * j + c, k + 1, 4] = z[4]
    return out


def hat_basis(steps: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Knot indices and the (steps, knots) matrix of hat functions of half-width ``width``."""
    knots = np.arange(0, steps + width - 1, width)
    knots = knots[knots < steps]
    k = np.arange(steps)[:, None]
    basis = np.clip(1.0 - np.abs(k - knots[None, :]) / width, 0.0, None)
    return knots, basis


@dataclass(frozen=True)
class ConstrainedNormOptimalLaw:
    """Norm-optimal ILC whose update respects input and state limits over the whole trial.

    Attributes:
        feedforward_limit: |learned acceleration| bound per axis (x, y, z), m/s².
        tilt_limit: |roll|, |pitch| bound on the predicted attitude, rad.
        knot_spacing: s between hat-function knots.
        regularization, smoothness: λ and μ as in :class:`NormOptimalLaw`, per sample.
        enforce: "constrain" (the QP) or "clip" (the twin that ignores the limits, then clips).
        state_stride: the attitude limit is imposed every this many samples.
    """

    feedforward_limit: tuple[float, float, float] = (1.0, 1.0, 1.0)
    tilt_limit: float = 0.6
    knot_spacing: float = 0.1
    regularization: float = 1e-6
    smoothness: float = 5e-3
    enforce: Literal["constrain", "clip"] = "constrain"
    state_stride: int = 5
    name: str = "constrained-norm-optimal"

    def __post_init__(self) -> None:
        lim = vector("feedforward_limit", self.feedforward_limit, 3)
        if np.any(lim <= 0):
            raise ValueError(f"feedforward_limit: must be > 0, got {lim.tolist()}")
        object.__setattr__(self, "feedforward_limit", tuple(lim.tolist()))
        positive("tilt_limit", self.tilt_limit)
        positive("knot_spacing", self.knot_spacing)
        positive("regularization", self.regularization)
        positive("smoothness", self.smoothness)
        if self.enforce not in ("constrain", "clip"):
            raise ValueError(f"enforce: expected 'constrain' or 'clip', got {self.enforce!r}")

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        model = step.linearize(record)
        new, activity = self.solve(model, record, ff, step.gain_scale)
        return LawUpdate(new, LawMemory(model, step.memory.estimate), activity)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> LiftedLaw:
        """The unconstrained update in the hat-function basis: exact while no limit is
        active (``constraint_activity`` 0), the linear part of the map otherwise."""
        w = pos.shape[1] // 3
        width = max(1, int(round(self.knot_spacing / record.control_period)))
        _, basis = hat_basis(w, width)
        bmat = np.kron(basis, np.eye(3))
        g = pos @ bmat
        d = np.kron(np.eye(w) - np.eye(w, k=-1), np.eye(3)) @ bmat
        hess = (g.T @ g + self.regularization * bmat.T @ bmat + self.smoothness * d.T @ d)
        lmat = bmat @ np.linalg.solve(hess, g.T)
        return LiftedLaw(np.eye(pos.shape[1]), lmat, np.zeros_like(lmat),
                         "unconstrained part (limits inactive)")

    def solve(self, model: LTVModel, record: TrialRecord, ff: np.ndarray,
              gain: float = 1.0) -> tuple[np.ndarray, float | None]:
        """The next feedforward (N, 3) and the fraction of active constraints."""
        import osqp

        n = record.steps
        width = max(1, int(round(self.knot_spacing / record.control_period)))
        knots, basis = hat_basis(n, width)
        m = len(knots)
        resp = _basis_responses(model.a, model.b, knots.astype(np.int64), float(width))
        # columns: coefficient (knot j, axis c) at index 3 j + c
        g_pos = resp[:, 1:, 0:3].reshape(3 * m, -1).T  # rows: instants 1..N, xyz interleaved
        e = record.error[1:].reshape(-1)
        # Δf = kron(basis, I3) c; the penalty terms in coefficient space
        bmat = sparse.kron(sparse.csr_matrix(basis), sparse.eye(3)).tocsc()
        diff = sparse.diags([np.ones(n), -np.ones(n - 1)], [0, -1])
        dmat = sparse.kron(diff, sparse.eye(3)) @ bmat
        hess = (g_pos.T @ g_pos + self.regularization * (bmat.T @ bmat).toarray()
                + self.smoothness * (dmat.T @ dmat).toarray())
        lin = -(g_pos.T @ e)
        if self.enforce == "clip":
            coeffs = np.linalg.solve(hess, -lin)
            new = ff + gain * (basis @ coeffs.reshape(m, 3))
            lim = np.asarray(self.feedforward_limit)
            return np.clip(new, -lim, lim), None
        # input limits at the knots: |ff(knot) + c| <= lim
        lim = np.tile(self.feedforward_limit, m)
        f_knots = ff[knots].reshape(-1)
        rows = [sparse.eye(3 * m)]
        lower = [-lim - f_knots]
        upper = [lim - f_knots]
        # predicted attitude along the trial (every state_stride samples)
        idx = np.arange(1, n + 1, self.state_stride)
        for col in (3, 4):
            g_att = resp[:, idx, col].T
            angle = record.states[np.minimum(idx, n - 1), col]
            rows.append(sparse.csr_matrix(g_att))
            lower.append(-self.tilt_limit - angle)
            upper.append(self.tilt_limit - angle)
        a_mat = sparse.vstack(rows).tocsc()
        lo, hi = np.concatenate(lower), np.concatenate(upper)
        # a limit already violated by the recorded flight cannot be met by a small change:
        # relax it to where it is (the QP stays feasible and does not make it worse)
        lo = np.minimum(lo, 0.0)
        hi = np.maximum(hi, 0.0)
        solver = osqp.OSQP()
        solver.setup(sparse.csc_matrix(2 * hess), 2 * lin, a_mat, lo, hi, verbose=False,
                     eps_abs=1e-8, eps_rel=1e-8, polishing=True, max_iter=20000)
        res = solver.solve()
        if res.info.status_val not in (1, 2):  # solved, solved inaccurately
            return ff.copy(), None
        coeffs = gain * res.x
        ac = a_mat @ coeffs
        active = np.mean((ac <= lo + 1e-6) | (ac >= hi - 1e-6))
        return ff + basis @ coeffs.reshape(m, 3), float(active)
