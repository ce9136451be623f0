"""The closed loop actually flown, linearized along a trial: a time-varying lifted model.

The closed loop of a compiled feedback controller and the controller's own plant model is
one map per control period, ``(x_k, c_k, f_k) → (x_{k+1}, c_{k+1})`` (plant state,
controller state, learned feedforward). Finite-difference Jacobians of that map along the
last trial give ``z_{k+1} = A_k z_k + B_k Δf_k`` and the position change ``Δy_k = C z_k``:
the lifted matrix ``P`` (Δy = P Δf) without ever forming it. The map is the same compiled
period every simulation flies (the controller's :func:`~quadilc.control.base.controller_step`
and :func:`~quadilc.plant.integrators.plant_period`), so any compiled controller can be
learned; attitude loop, cross-axis coupling and the time variation along the path are all
in it (docs/learning.md: an axis-by-axis double integrator or one impulse response is not
enough).

The norm-optimal update ``min ‖e − P Δ‖²_Q + ‖Δ‖²_R`` is then an LQ tracking problem on that
model, solved exactly by a backward Riccati recursion and a forward pass (Amann, Owens &
Rogers 1996): O(N n³) time, O(N n²) memory, no N×N matrix.
"""

from __future__ import annotations

import copy
import multiprocessing
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numba
import numpy as np

from quadilc._validate import positive
from quadilc.control.base import controller_step
from quadilc.plant.dynamics import paper_plant
from quadilc.plant.integrators import plant_period


@dataclass(frozen=True)
class LTVModel:
    """``z_{k+1} = A_k z_k + B_k Δf_k``, ``Δy_k = z_k[:3]`` for k = 0..N−1.

    Attributes:
        a: (N, n, n); b: (N, n, F). z = [plant state (12), carried controller state]; F
            feedforward channels.
    """

    a: np.ndarray
    b: np.ndarray

    @property
    def steps(self) -> int:
        return self.a.shape[0]

    def apply(self, delta: np.ndarray) -> np.ndarray:
        """Δy (N + 1, 3) for a feedforward change Δf (N, F): one forward run, O(N n²)."""
        return _forward(self.a, self.b, np.ascontiguousarray(delta, dtype=float))


@numba.njit(cache=True)
def _forward(a, b, delta):  # type: ignore[no-untyped-def]
    n_steps, n = a.shape[0], a.shape[1]
    z = np.zeros(n)
    out = np.zeros((n_steps + 1, 3))
    for k in range(n_steps):
        z = a[k] @ z + b[k] @ delta[k]
        out[k + 1] = z[:3]
    return out


#: Fewer samples than this per thread are linearized in the calling thread alone.
_SAMPLES_PER_THREAD = 100


def _threads() -> int:
    """Threads for the linearization: numba's setting (``NUMBA_NUM_THREADS``, default the
    CPU count), or one in a worker process of a pool, which is itself one of many."""
    if multiprocessing.parent_process() is not None:
        return 1
    return max(1, int(numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]


@numba.njit(cache=True, nogil=True)
def _linearize_range(lo, hi, states, cstates, ffs, carried, ctrl, plant, ceiling, dt, n_sub,  # type: ignore[no-untyped-def]
                     a_out, b_out):
    """The Jacobians of samples ``lo .. hi − 1`` into ``a_out``, ``b_out`` (without the GIL:
    threads take disjoint ranges, each with its own ``ctrl``, whose work arrays every step
    overwrites)."""
    nc = carried.shape[0]
    n = 12 + nc
    m = ffs.shape[1]
    d_zero = np.zeros((2 * n_sub + 1, 6))
    healthy = np.ones(4)
    u = np.empty(4)
    rotor = np.empty(4)
    base_next = np.empty(n)
    pert_next = np.empty(n)
    for k in range(lo, hi):
        for j in range(n + m + 1):  # the unperturbed step, then n states and m inputs
            x = states[k].copy()
            cs = cstates[k].copy()
            ff = ffs[k].copy()
            if j > 0:
                jj = j - 1
                if jj < 12:
                    h = 1e-6 * max(1.0, abs(x[jj]))
                    x[jj] += h
                elif jj < n:
                    h = 1e-6 * max(1.0, abs(cs[carried[jj - 12]]))
                    cs[carried[jj - 12]] += h
                else:
                    h = 1e-6
                    ff[jj - n] += h
            controller_step(ctrl, k, x, cs, ff, u)
            # rotors follow the command within the period (the model has no lag)
            rotor[:] = 0.0
            plant_period(plant, x, rotor, u, d_zero, dt, n_sub, ceiling, healthy)
            target = base_next if j == 0 else pert_next
            for i in range(12):
                target[i] = x[i]
            for i in range(nc):
                target[12 + i] = cs[carried[i]]
            if j > 0:
                jj = j - 1
                for i in range(n):
                    col = (pert_next[i] - base_next[i]) / h
                    if jj < n:
                        a_out[k, i, jj] = col
                    else:
                        b_out[k, i, jj - n] = col


def linearize_closed_loop(controller, states: np.ndarray, cstates: np.ndarray,  # type: ignore[no-untyped-def]
                          feedforward: np.ndarray, plant_substeps: int = 10,
                          plant: object = None) -> LTVModel:
    """Jacobians of one closed-loop period of ``controller`` and its model along a trial.

    ``controller`` is a compiled feedback controller (``bundle``, ``model``,
    ``carried_state``, ``control_period``; :class:`~quadilc.control.controllers.
    FeedbackController`). ``states`` (N, 12) and ``cstates`` (N, C) are the measured plant
    state and the controller state before each step, ``feedforward`` (N, F) the learned
    input that was applied. Held moves of loops that run less often than every period are
    held at their recorded values (a time-varying model of a multi-rate loop is exact in
    that sense). ``plant`` is the model plant's kernel bundle (default: the paper model of
    ``controller.model`` without motor lag).
    """
    model = replace(controller.model, motor_time_constant=0.0)
    carried = controller.carried_state
    n_steps = states.shape[0]
    n = 12 + len(carried)
    m = feedforward.shape[1]
    a = np.zeros((n_steps, n, n))
    b = np.zeros((n_steps, n, m))
    dt = controller.control_period / plant_substeps
    args = (np.ascontiguousarray(states), np.ascontiguousarray(cstates),
            np.ascontiguousarray(feedforward), carried)
    tail = (paper_plant(model) if plant is None else plant,
            float(model.max_rotor_thrust), dt, plant_substeps, a, b)
    # the samples are independent: threads take contiguous shares
    parts = max(1, min(_threads(), n_steps // _SAMPLES_PER_THREAD))
    if parts == 1:
        _linearize_range(0, n_steps, *args, controller.bundle, *tail)
        return LTVModel(a, b)
    bounds = [i * n_steps // parts for i in range(parts + 1)]
    bundles = [controller.bundle, *(copy.deepcopy(controller.bundle) for _ in range(parts - 1))]
    with ThreadPoolExecutor(parts) as pool:
        done = [pool.submit(_linearize_range, bounds[i], bounds[i + 1], *args, bundles[i], *tail)
                for i in range(parts)]
        for f in done:
            f.result()
    return LTVModel(a, b)


@numba.njit(cache=True)
def _riccati(a, b, err, q, r, r_rate):  # type: ignore[no-untyped-def]
    """LQ tracking on the model augmented with the previous feedforward change.

    Augmented state ``[z_k, Δ_{k−1}]``, input ``w_k = Δ_k − Δ_{k−1}``; stage cost
    ``q ‖e_k − z_k[:3]‖² + r ‖Δ_{k−1}‖² + r_rate ‖w_k‖²``. Penalizing the increments keeps
    the learned signal smooth, where a per-sample penalty alone lets it spike to reach the
    errors of the first and last samples (which the relative degree makes almost unreachable).
    """
    n_steps, n, mi = a.shape[0], a.shape[1], b.shape[2]
    m = n + mi
    s_mat = np.zeros((m, m))
    s_vec = np.zeros(m)
    for i in range(3):
        s_mat[i, i] = q
        s_vec[i] = q * err[n_steps, i]
    for i in range(mi):
        s_mat[n + i, n + i] = r
    gains = np.empty((n_steps, mi, m))
    offsets = np.empty((n_steps, mi))
    r_eye = r_rate * np.eye(mi)
    aa = np.zeros((m, m))
    bb = np.zeros((m, mi))
    for i in range(mi):
        aa[n + i, n + i] = 1.0
        bb[n + i, i] = 1.0
    for k in range(n_steps - 1, -1, -1):
        aa[:n, :n] = a[k]
        aa[:n, n:] = b[k]
        bb[:n, :] = b[k]
        sb = s_mat @ bb
        g = r_eye + bb.T @ sb
        g_inv = np.linalg.inv(g)
        kk = g_inv @ (sb.T @ aa)
        kf = g_inv @ (bb.T @ s_vec)
        gains[k] = kk
        offsets[k] = kf
        acl = aa - bb @ kk
        s_vec = acl.T @ s_vec
        s_mat = aa.T @ (s_mat @ acl)
        s_mat = 0.5 * (s_mat + s_mat.T)
        if k > 0:
            for i in range(3):
                s_mat[i, i] += q
                s_vec[i] += q * err[k, i]
            for i in range(mi):
                s_mat[n + i, n + i] += r
    z = np.zeros(m)
    delta = np.empty((n_steps, mi))
    for k in range(n_steps):
        w = offsets[k] - gains[k] @ z
        aa[:n, :n] = a[k]
        aa[:n, n:] = b[k]
        bb[:n, :] = b[k]
        z = aa @ z + bb @ w
        delta[k] = z[n:]
    return delta


def norm_optimal_step(model: LTVModel, error: np.ndarray, regularization: float = 1e-6,
                      smoothness: float = 1e-2) -> np.ndarray:
    """The norm-optimal change of the feedforward, (N, F), for ``error`` (N + 1, 3) m.

    Minimizes ``Σ_k ‖e_k − Δy_k‖² + regularization ‖Δf_k‖² + smoothness ‖Δf_k − Δf_{k−1}‖²``
    on ``model`` (Δy = P Δf); ``error`` is the last trial's reference − measured position at
    instants 0..N.
    """
    if error.shape != (model.steps + 1, 3):
        raise ValueError(f"error: expected shape {(model.steps + 1, 3)}, got {error.shape}")
    return _riccati(model.a, model.b, np.ascontiguousarray(error, dtype=float), 1.0,
                    positive("regularization", regularization), positive("smoothness", smoothness))
