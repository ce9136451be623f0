"""The paper's per-axis MPC: condensed QP, set up once, solved exactly every step.

Each axis is a double integrator ``s = [position, rate]`` sampled at the loop's period T with
the commanded acceleration as input (the Jacobian model; the exact inversion of thrust and
moments in :mod:`quadilc.control.cascade` makes the axes decouple this way). The decision
variables are the deviations ``δ_j`` (j < M) of the acceleration from the steady input
``a_ref − d̂`` (reference feedforward minus the estimated input disturbance), held after the
control horizon M, plus one slack ε of the soft output constraints. Cost over the prediction
horizon p:

    J = Σ_i q (p_i − w_i)² + q_rate (v_i − v_ref,i)² + Σ_j r δ_j² + ρ ε²,

with ``w`` the paper's first-order softened reference ``w_i = α w_{i−1} + (1 − α) r_i``,
``w_0`` the measured position (solved in tracking-error coordinates, where it reads
``w_i − r_i = α^i (p_0 − r_0)``). Hard input bounds ``u_min ≤ a_ref − d̂ + δ ≤ u_max``; soft
output bounds ``|p_i − r_i| ≤ e_max + ε``. Weighting δ rather than the absolute input is what
leaves no steady error under a constant disturbance (with the estimate d̂ of
:func:`update_disturbance_estimate`, the paper's feedback correction).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc._validate import finite, nonnegative, positive, positive_int
from quadilc.control.base import FLAG_QP_FAILED, FLAG_SLACK
from quadilc.control.loop_laws import law_command, law_estimate, law_predict, periods_in
from quadilc.control.qp import (
    QP_SOLVED,
    QPData,
    free_derivative,
    free_set_holds,
    setup_qp,
    solution_derivative,
    solve_qp_kernel,
)

#: Stand-in for an absent bound: finite so the QP data stay finite, never active.
UNBOUNDED = 1e6
#: Slack ε (m or rad) above which a solve counts as violating its soft output bounds. With
#: the bounds met the optimum has ε = 0 exactly (ε is decoupled in the cost and bounded
#: below by 0), so any tolerance far below the bounds' own scale separates the two cases.
SLACK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class MPCSettings:
    """Tuning of one loop's per-axis MPC.

    Attributes:
        period: the loop's sampling time T, s (the paper gives none; see the README).
        horizon: prediction horizon p (paper: 10).
        control_horizon: control horizon M ≤ p (paper: 5); inputs held after M.
        q: weight on the position (angle) error (paper: 1).
        q_rate: weight on the rate error (0 = the paper's position-only reading).
        r: weight on the input deviation (paper: 0.1).
        alpha: reference-softening factor in [0, 1) (0 = no softening).
        rho: weight of the soft-constraint slack.
        error_bound: soft bound on |position − reference| over the horizon (m or rad).
        correction_gain: gain K in (0, 1] of the feedback correction from the one-step
            prediction error (the input-disturbance estimate update).
    """

    period: float
    horizon: int = 10
    control_horizon: int = 5
    q: float = 1.0
    q_rate: float = 0.0
    r: float = 0.1
    alpha: float = 0.0
    rho: float = 100.0
    error_bound: float = 3.0
    correction_gain: float = 0.02

    def __post_init__(self) -> None:
        positive("period", self.period)
        positive_int("horizon", self.horizon)
        positive_int("control_horizon", self.control_horizon)
        if self.control_horizon > self.horizon:
            raise ValueError(f"control_horizon: M = {self.control_horizon} exceeds the "
                             f"horizon p = {self.horizon}")
        positive("q", self.q)
        nonnegative("q_rate", self.q_rate)
        positive("r", self.r)
        positive("rho", self.rho)
        positive("error_bound", self.error_bound)
        a = finite("alpha", self.alpha)
        if not 0.0 <= a < 1.0:
            raise ValueError(f"alpha: must be in [0, 1), got {a}")
        g = finite("correction_gain", self.correction_gain)
        if not 0.0 <= g <= 1.0:
            raise ValueError(f"correction_gain: must be in [0, 1], got {g}")

    def bundle(self, control_period: float, period: float) -> MPCLaw:
        """The axis MPC as the cascade's kernels read it (a loop law, see loop_laws)."""
        return MPCLaw(build_axis_mpc(self, control_period), periods_in("period", period,
                                                                       control_period),
                      periods_in("period", self.period, control_period))

    def lookahead(self, control_period: float) -> int:
        return periods_in("period", self.period, control_period) * self.horizon


class AxisMPCData(NamedTuple):
    """Constant matrices of one axis MPC (see :func:`build_axis_mpc`)."""

    phi: np.ndarray  # (2p, 2): free response of [e_i, ė_i] to the initial error
    gamma: np.ndarray  # (2p, M): response to the moves δ_j (held after M)
    q_diag: np.ndarray  # (2p,)
    scalars: np.ndarray  # [alpha, error_bound, correction_gain, period]
    est_a: np.ndarray  # (2, 2): one-step model at the control period, for the estimator
    est_b: np.ndarray  # (2,)
    est_bpinv: np.ndarray  # (2,): least-squares inverse of est_b
    qp: QPData
    f: np.ndarray  # work arrays, (M + 1,)
    b: np.ndarray  # (2M + 1 + 2p,)
    z: np.ndarray  # (M + 1,)
    free: np.ndarray  # (2p,)
    ff_acc: np.ndarray  # (p,): feedforward over the horizon, filled by the caller
    sens_f: np.ndarray  # (M + 1, 5): slopes of f against (e, ė, d̂, u_min, u_max)
    sens_b: np.ndarray  # (2M + 1 + 2p, 5): slopes of b against the same
    dz: np.ndarray  # work, (M + 1, 5): the solution's derivatives (axis_mpc_gradient)
    free_dz: np.ndarray  # (M + 1, 5): those derivatives with no active row (constant)
    free_rates: np.ndarray  # (2M + 1 + 2p, 5): each row's slack rate then (qp.free_derivative)


def _double_integrator(t: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[1.0, t], [0.0, 1.0]]), np.array([0.5 * t * t, t])


def build_axis_mpc(s: MPCSettings, control_period: float) -> AxisMPCData:
    """Condense the horizon into a QP once; only its vectors change each step."""
    p, m = s.horizon, s.control_horizon
    a, b = _double_integrator(s.period)
    phi = np.zeros((2 * p, 2))
    gamma = np.zeros((2 * p, m))
    powers = [np.linalg.matrix_power(a, i) for i in range(p + 1)]
    for i in range(1, p + 1):
        phi[2 * i - 2:2 * i] = powers[i]
        for j in range(i):
            col = powers[i - 1 - j] @ b
            gamma[2 * i - 2:2 * i, min(j, m - 1)] += col
    q_diag = np.tile([s.q, s.q_rate], p)
    h = np.zeros((m + 1, m + 1))
    h[:m, :m] = 2.0 * (gamma.T @ (q_diag[:, None] * gamma) + s.r * np.eye(m))
    h[m, m] = 2.0 * s.rho
    pos_rows = gamma[0::2]
    rows = [np.hstack([np.eye(m), np.zeros((m, 1))]),
            np.hstack([-np.eye(m), np.zeros((m, 1))]),
            np.hstack([np.zeros((1, m)), -np.ones((1, 1))]),
            np.hstack([pos_rows, -np.ones((p, 1))]),
            np.hstack([-pos_rows, -np.ones((p, 1))])]
    constraints = np.vstack(rows)
    sens_f, sens_b = _sensitivities(phi, gamma, q_diag, s.alpha, constraints.shape[0])
    # warm start: consecutive steps mostly share their active set (same bits as cold)
    qp = setup_qp(h, constraints, warm_start=True)
    free_dz = np.zeros((m + 1, 5))
    free_rates = np.zeros((constraints.shape[0], 5))
    free_derivative(qp, sens_f, sens_b, free_dz, free_rates)
    ea, eb = _double_integrator(control_period)
    return AxisMPCData(
        phi=phi, gamma=gamma,
        q_diag=q_diag,
        scalars=np.array([s.alpha, s.error_bound, s.correction_gain, s.period]),
        est_a=ea, est_b=eb, est_bpinv=eb / float(eb @ eb),
        qp=qp,
        f=np.zeros(m + 1), b=np.zeros(constraints.shape[0]), z=np.zeros(m + 1),
        free=np.zeros(2 * p), ff_acc=np.zeros(p), sens_f=sens_f, sens_b=sens_b,
        dz=np.zeros((m + 1, 5)), free_dz=free_dz, free_rates=free_rates)


@numba.njit(cache=True, _nrt=False, inline="always")  # type: ignore[call-overload]
def solve_axis_mpc(data, err_pos, err_rate, ff_acc, dhat, u_min, u_max):  # type: ignore[no-untyped-def]
    """First move δ_0 of one axis and the QP status.

    Works in tracking-error coordinates (``e = state − reference``, ``ë = δ`` once the
    feedforward ``ff_acc − d̂`` is applied), so the prediction is exact for any reference.
    ``ff_acc`` (p,) is the reference acceleration over steps 0..p−1 (for the input bounds),
    ``dhat`` the estimated input disturbance (acceleration units), ``u_min``/``u_max`` the
    bounds on the commanded acceleration ``ff_acc − d̂ + δ``. The softened target is
    ``w_i = α^i e_0`` (the paper's first-order filter in error form). On an unsolved QP the
    fallback is δ_0 = 0 (feedforward plus disturbance compensation), and the status says so.
    """
    p = ff_acc.shape[0]
    m = data.gamma.shape[1]
    alpha = data.scalars[0]
    e_max = data.scalars[1]
    free = data.free
    for r in range(2 * p):
        free[r] = data.phi[r, 0] * err_pos + data.phi[r, 1] * err_rate
    f = data.f
    b = data.b
    w = err_pos
    for j in range(m):
        f[j] = 0.0
    for i in range(p):
        w = alpha * w
        ep = (free[2 * i] - w) * data.q_diag[2 * i]
        ev = free[2 * i + 1] * data.q_diag[2 * i + 1]
        for j in range(m):
            f[j] += 2.0 * (data.gamma[2 * i, j] * ep + data.gamma[2 * i + 1, j] * ev)
    f[m] = 0.0
    for j in range(m):
        c = ff_acc[j] - dhat
        b[j] = u_max - c
        b[m + j] = -(u_min - c)
    b[2 * m] = 0.0
    for i in range(p):
        b[2 * m + 1 + i] = e_max - free[2 * i]
        b[2 * m + 1 + p + i] = e_max + free[2 * i]
    status = solve_qp_kernel(data.qp, f, b, data.z)
    if status != QP_SOLVED:
        return 0.0, status
    return data.z[0], status


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def axis_mpc_gradient(data, steps, grad):  # type: ignore[no-untyped-def]
    """Exact derivative of the last :func:`solve_axis_mpc`'s move δ_0 with respect to
    ``(err_pos, err_rate, dhat, u_min, u_max)``, into ``grad`` (5,), without re-solving.

    The QP's data are affine in those five (``f`` in the errors, ``b`` in all of them, with
    the constant slopes ``data.sens_f``, ``data.sens_b``), and for a fixed active set the
    QP's solution is affine in its data (:func:`~quadilc.control.qp.solution_derivative`);
    the chain of the two is exact. Returns False where that is not the move's derivative:
    a change of input ``c`` by up to ``steps[c]`` would alter the active set (a kink: the
    caller re-solves for a one-sided slope), or the QP was not solved (the move is then the
    fallback 0).
    """
    if free_set_holds(data.qp, data.b, data.free_rates, steps):
        # no active row (the common case): the derivative is a constant of the MPC
        for c in range(5):
            grad[c] = data.free_dz[0, c]
        return True
    return _active_set_gradient(data, steps, grad)


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _active_set_gradient(data, steps, grad):  # type: ignore[no-untyped-def]
    """:func:`axis_mpc_gradient` with rows active: from the solve's factorisation. (A call
    of its own: in the same function as the fast path it made that path 3x slower,
    measured.)"""
    stable = solution_derivative(data.qp, data.b, data.sens_f, data.sens_b, steps, data.dz)
    for c in range(5):
        grad[c] = data.dz[0, c]
    return stable


def _sensitivities(phi: np.ndarray, gamma: np.ndarray, q_diag: np.ndarray, alpha: float,
                   rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The constant slopes of the QP's ``f`` (M + 1, 5) and ``b`` (rows, 5) with respect to
    ``(err_pos, err_rate, dhat, u_min, u_max)``, as :func:`solve_axis_mpc` builds them."""
    p, m = phi.shape[0] // 2, gamma.shape[1]
    sf = np.zeros((m + 1, 5))
    sb = np.zeros((rows, 5))
    for i in range(p):
        # f_j = Σ_i 2 (γ_2i,j q_2i (free_2i − α^(i+1) e) + γ_2i+1,j q_2i+1 free_2i+1)
        w = alpha ** (i + 1)
        sf[:m, 0] += 2.0 * (gamma[2 * i] * q_diag[2 * i] * (phi[2 * i, 0] - w)
                            + gamma[2 * i + 1] * q_diag[2 * i + 1] * phi[2 * i + 1, 0])
        sf[:m, 1] += 2.0 * (gamma[2 * i] * q_diag[2 * i] * phi[2 * i, 1]
                            + gamma[2 * i + 1] * q_diag[2 * i + 1] * phi[2 * i + 1, 1])
        # the soft bounds e_max ∓ free_2i
        sb[2 * m + 1 + i, :2] = -phi[2 * i]
        sb[2 * m + 1 + p + i, :2] = phi[2 * i]
    # the input bounds u_max − (ff − d̂) and −u_min + (ff − d̂); the slack's row is 0
    sb[:m, 2] = 1.0
    sb[:m, 4] = 1.0
    sb[m:2 * m, 2] = -1.0
    sb[m:2 * m, 3] = -1.0
    return sf, sb


@numba.njit(cache=True, inline="always")
def update_disturbance_estimate(data, dhat, pred_pos, pred_vel, pos, vel):  # type: ignore[no-untyped-def]
    """The paper's feedback correction: move d̂ along the one-step prediction error."""
    err_p = pos - pred_pos
    err_v = vel - pred_vel
    return dhat + data.scalars[2] * (data.est_bpinv[0] * err_p + data.est_bpinv[1] * err_v)


@numba.njit(cache=True, inline="always")
def predict_one_step(data, pos, vel, accel):  # type: ignore[no-untyped-def]
    """One control period of the axis model under ``accel`` (applied + d̂)."""
    a = data.est_a
    bb = data.est_b
    return (a[0, 0] * pos + a[0, 1] * vel + bb[0] * accel,
            a[1, 0] * pos + a[1, 1] * vel + bb[1] * accel)


class MPCLaw(NamedTuple):
    """The MPC as a loop law of the cascade.

    Attributes:
        mpc: the condensed QP and its models.
        every: control periods between re-solves (the move is held in between).
        prediction_steps: control periods per step of the prediction model.
    """

    mpc: AxisMPCData
    every: int
    prediction_steps: int


@numba.njit(cache=True, inline="always")
def _bounded(dhat, lim):  # type: ignore[no-untyped-def]
    # anti-windup: a disturbance estimate beyond the command range cannot be compensated,
    # and when the rotors saturate unseen (a fault) the estimate would otherwise run away
    span = 0.5 * max(abs(lim[0]), abs(lim[1]))
    return min(span, max(-span, dhat))


@implements(law_estimate, MPCLaw, nrt=False, inline=True)
def _mpc_estimate(law, cs, base, pos, rate, lim):  # type: ignore[no-untyped-def]
    cs[base] = _bounded(update_disturbance_estimate(law.mpc, cs[base], cs[base + 1],
                                                    cs[base + 2], pos, rate), lim)


@implements(law_command, MPCLaw, nrt=False, inline=True)
def _mpc_command(law, cs, base, k, err, err_rate, table, col, lim):  # type: ignore[no-untyped-def]
    flags = 0
    if k % law.every == 0:
        fa = law.mpc.ff_acc
        h = law.prediction_steps
        for i in range(fa.shape[0]):
            fa[i] = table[k + i * h, col]
        move, status = solve_axis_mpc(law.mpc, err, err_rate, fa, cs[base], lim[0], lim[1])
        if status != QP_SOLVED:
            flags |= FLAG_QP_FAILED
        elif law.mpc.z[law.mpc.gamma.shape[1]] > SLACK_TOLERANCE:
            flags |= FLAG_SLACK
        cs[base + 3] = move
    return table[k, col] - cs[base] + cs[base + 3], flags


@implements(law_predict, MPCLaw, nrt=False, inline=True)
def _mpc_predict(law, cs, base, pos, rate, applied):  # type: ignore[no-untyped-def]
    cs[base + 1], cs[base + 2] = predict_one_step(law.mpc, pos, rate, applied + cs[base])
