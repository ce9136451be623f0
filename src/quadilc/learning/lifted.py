"""The closed loop actually flown, linearized along a trial: a time-varying lifted model.

The closed loop of a compiled feedback controller and the controller's own plant model is
one map per control period, ``(x_k, c_k, f_k) → (x_{k+1}, c_{k+1})`` (plant state,
controller state, learned feedforward). Its Jacobians along the last trial give
``z_{k+1} = A_k z_k + B_k Δf_k`` and the position change ``Δy_k = C z_k``: the lifted matrix
``P`` (Δy = P Δf) without ever forming it. The map is the same compiled period every
simulation flies (the controller's :func:`~quadilc.control.base.controller_step` and
:func:`~quadilc.plant.integrators.plant_period`), so any compiled controller can be learned;
attitude loop, cross-axis coupling and the time variation along the path are all in it
(docs/learning.md: an axis-by-axis double integrator or one impulse response is not enough).

The period's Jacobian is the chain of the controller step's and the plant period's. The
plant's is exact for the paper model (the RK4 tangent through the rotor limits; finite
differences of the period for any other plant bundle). The cascade's is the chain over its
blocks: an MPC axis's move from its QP's active set (the solution is affine in the QP's data
for a fixed set: one solve per axis, not one per perturbed input; differenced with
re-solves where the set is at a kink), the other axis laws, the inversion and the
allocation by finite differences of their own few inputs; any other compiled controller's
step is differenced whole. Samples are
independent and are shared between threads.

The norm-optimal update ``min ‖e − P Δ‖²_Q + ‖Δ‖²_R`` is then an LQ tracking problem on that
model, solved exactly by a backward Riccati recursion and a forward pass (Amann, Owens &
Rogers 1996): O(N n³) time, O(N n²) memory, no N×N matrix.
"""

from __future__ import annotations

import copy
import math
import multiprocessing
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
from numba import types
from numba.extending import overload

from quadilc._validate import positive
from quadilc.control.base import controller_step
from quadilc.control.cascade import (
    CARRIED_STATE,
    CONTROLLER_STATE_SIZE,
    CS_ATT,
    CS_POS,
    CS_STARTED,
    OUTPUT_MOMENTS,
    CascadeData,
    _wrap,
    attitude_limits_at,
    braking_guard,
    guarded_vertical_force,
)
from quadilc.control.loop_laws import AXIS_SLOTS, law_command, law_estimate, law_predict
from quadilc.control.mpc import MPCLaw, axis_mpc_gradient
from quadilc.plant.dynamics import PaperPlant, paper_plant
from quadilc.plant.integrators import _mix, plant_period
from quadilc.plant.mixer import allocate_with_priority, clip_rotor_forces, forces_from_input


@dataclass(frozen=True)
class LTVModel:
    """``z_{k+1} = A_k z_k + B_k Δf_k``, ``Δy_k = z_k[:3]`` for k = 0..N−1.

    Attributes:
        a: (N, n, n); b: (N, n, F). z = [plant state (12), carried controller state]; F
            feedforward channels.
    """

    a: np.ndarray
    b: np.ndarray
    #: the model's Riccati gains (``K_k``, ``G_k⁻¹``) by (regularization, smoothness): a
    #: cache, since they depend on the model and the weights alone (:meth:`NormOptimalSolver.
    #: factor`); a model is never written after it is built, so they stay valid. Arrays, not
    #: solvers: a solver refers to its model, and the cycle would keep a dropped model (1.4 GB
    #: at 200k samples) until the cyclic collector happened to run
    factored: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, compare=False, repr=False)

    @property
    def steps(self) -> int:
        return self.a.shape[0]

    def apply(self, delta: np.ndarray) -> np.ndarray:
        """Δy (N + 1, 3) for a feedforward change Δf (N, F): one forward run, O(N n²)."""
        return _forward(self.a, self.b, np.ascontiguousarray(delta, dtype=float))


@numba.njit(cache=True, nogil=True, inline="always")
def _step(a, b, k, z, delta, nxt):  # type: ignore[no-untyped-def]
    """``nxt = A_k z + B_k δ_k``, written out: two small BLAS products per sample cost their
    call and a temporary each, five times the arithmetic at n = 30."""
    n, m = b.shape[1], b.shape[2]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += a[k, i, j] * z[j]
        for j in range(m):
            s += b[k, i, j] * delta[k, j]
        nxt[i] = s


@numba.njit(cache=True, nogil=True)
def _forward(a, b, delta):  # type: ignore[no-untyped-def]
    n_steps, n = b.shape[0], b.shape[1]
    z = np.zeros(n)
    nxt = np.empty(n)
    out = np.zeros((n_steps + 1, 3))
    for k in range(n_steps):
        _step(a, b, k, z, delta, nxt)
        z, nxt = nxt, z
        for i in range(3):
            out[k + 1, i] = z[i]
    return out


#: Fewer samples than this per thread are linearized in the calling thread alone.
_SAMPLES_PER_THREAD = 100


def _threads() -> int:
    """Threads for the linearization: numba's setting (``NUMBA_NUM_THREADS``, default the
    CPU count), or one in a worker process of a pool, or in a worker thread of a batch
    (:func:`quadilc.sim.batch.simulate_batch`), which is itself one of many."""
    if multiprocessing.parent_process() is not None or _in_batch_worker():
        return 1
    return max(1, int(numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]


def _in_batch_worker() -> bool:
    import threading

    return threading.current_thread() is not threading.main_thread() and getattr(
        threading.current_thread(), "quadilc_batch_worker", False)


@numba.njit(cache=True, nogil=True)
def _controller_jacobian(ctrl, k, point, carried, work, jac):  # type: ignore[no-untyped-def]
    """Finite-difference Jacobian of the controller step at sample ``k``, about ``point`` =
    (measured state (12), controller state, feedforward (F)): the command (4) and the
    carried controller state (C) with respect to ``z = [measured state, carried state,
    feedforward]``, into ``jac`` (4 + C, 12 + C + F). ``work`` = (x, cs, ff, u, u_base) work
    arrays; ``u_base`` receives the unperturbed command."""
    x0, cs0, ff0 = point
    x, cs, ff, u, u_base = work
    nc = carried.shape[0]
    n = 12 + nc
    m = ff0.shape[0]
    base_c = np.empty(nc)
    for j in range(n + m + 1):  # the unperturbed step, then n states and m inputs
        for i in range(12):
            x[i] = x0[i]
        for i in range(cs0.shape[0]):
            cs[i] = cs0[i]
        for i in range(m):
            ff[i] = ff0[i]
        h = 0.0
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
        if j == 0:
            for i in range(4):
                u_base[i] = u[i]
            for i in range(nc):
                base_c[i] = cs[carried[i]]
        else:
            jj = j - 1
            for i in range(4):
                jac[i, jj] = (u[i] - u_base[i]) / h
            for i in range(nc):
                jac[4 + i, jj] = (cs[carried[i]] - base_c[i]) / h


@numba.njit(cache=True, nogil=True)
def _plant_jacobian_fd(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent):  # type: ignore[no-untyped-def]
    """Finite-difference Jacobian (12, 16) of the model plant over one period with respect to
    its state (12) and the command (4), for any plant bundle."""
    healthy = np.ones(4)
    rotor = np.empty(4)
    x = np.empty(12)
    u = np.empty(4)
    base = np.empty(12)
    for j in range(17):
        for i in range(12):
            x[i] = x0[i]
        for i in range(4):
            u[i] = u0[i]
        h = 0.0
        if j > 0:
            jj = j - 1
            if jj < 12:
                h = 1e-6 * max(1.0, abs(x[jj]))
                x[jj] += h
            else:
                h = 1e-6 * max(1.0, abs(u[jj - 12]))
                u[jj - 12] += h
        # rotors follow the command within the period (the model has no lag)
        rotor[:] = 0.0
        plant_period(plant, x, rotor, u, d_zero, dt, n_sub, ceiling, healthy)
        if j == 0:
            for i in range(12):
                base[i] = x[i]
        else:
            for i in range(12):
                tangent[i, j - 1] = (x[i] - base[i]) / h


@numba.njit(cache=True, nogil=True, inline="always")
def _paper_tangent_derivative(x, t, u1, u2, u3, u4, p, out, dout):  # type: ignore[no-untyped-def]
    """The paper model's dX/dt at ``x`` (no disturbance) into ``out`` and its directional
    derivatives along the 16 columns of ``t`` (12 state rows; columns 12..15 also carry a
    unit change of u1..u4) into ``dout``."""
    m, arm, ix, iy, iz, g = p.mass, p.arm_length, p.Ix, p.Iy, p.Iz, p.gravity
    cphi, sphi = math.cos(x[3]), math.sin(x[3])
    cth, sth = math.cos(x[4]), math.sin(x[4])
    cpsi, spsi = math.cos(x[5]), math.sin(x[5])
    pr, qr, rr = x[9], x[10], x[11]
    a6 = cphi * sth * cpsi + sphi * spsi
    a7 = cphi * sth * spsi - sphi * cpsi
    a8 = cphi * cth
    for i in range(6):
        out[i] = x[6 + i]
    out[6] = a6 * u1 / m
    out[7] = a7 * u1 / m
    out[8] = a8 * u1 / m - g
    out[9] = ((iy - iz) * qr * rr + u2 * arm) / ix
    out[10] = ((iz - ix) * pr * rr + u3 * arm) / iy
    out[11] = ((ix - iy) * qr * pr + u4) / iz
    um = u1 / m
    a6p = (-sphi * sth * cpsi + cphi * spsi) * um
    a6t = cphi * cth * cpsi * um
    a6s = (-cphi * sth * spsi + sphi * cpsi) * um
    a7p = (-sphi * sth * spsi - cphi * cpsi) * um
    a7t = cphi * cth * spsi * um
    a7s = (cphi * sth * cpsi + sphi * spsi) * um
    a8p = -sphi * cth * um
    a8t = -cphi * sth * um
    cx = (iy - iz) / ix
    cy = (iz - ix) / iy
    cz = (ix - iy) / iz
    for j in range(16):
        for i in range(6):
            dout[i, j] = t[6 + i, j]
        dp, dt_, ds = t[3, j], t[4, j], t[5, j]
        dout[6, j] = a6p * dp + a6t * dt_ + a6s * ds
        dout[7, j] = a7p * dp + a7t * dt_ + a7s * ds
        dout[8, j] = a8p * dp + a8t * dt_
        dpr, dqr, drr = t[9, j], t[10, j], t[11, j]
        dout[9, j] = cx * (rr * dqr + qr * drr)
        dout[10, j] = cy * (rr * dpr + pr * drr)
        dout[11, j] = cz * (pr * dqr + qr * dpr)
    dout[6, 12] += a6 / m
    dout[7, 12] += a7 / m
    dout[8, 12] += a8 / m
    dout[9, 13] += arm / ix
    dout[10, 14] += arm / iy
    dout[11, 15] += 1.0 / iz


@numba.njit(cache=True, nogil=True)
def _paper_jacobian(p, x0, u_cmd, ceiling, dt, n_sub, tangent):  # type: ignore[no-untyped-def]
    """Exact Jacobian (12, 16) of the paper model without motor lag or disturbance over one
    period (``n_sub`` RK4 steps of ``dt``) with respect to its state and the command: the RK4
    tangent, times the rotor limits' derivative (a rotor at a limit does not follow)."""
    k = p.yaw_moment_coefficient
    target = np.empty(4)
    forces_from_input(u_cmd[0], u_cmd[1], u_cmd[2], u_cmd[3], k, target)
    clipped = target.copy()
    clip_rotor_forces(clipped, p.min_rotor_thrust, ceiling)
    ua = np.empty(4)
    _mix(clipped, k, ua)
    # the applied input's derivative with respect to the command: mixer . free . inverse
    g = np.zeros((4, 4))
    col = np.empty(4)
    out = np.empty(4)
    moved = np.empty(4)
    for j in range(4):
        # the rotor limits' one-sided slope along command j, as finite differences see it
        h = 1e-6 * max(1.0, abs(u_cmd[j]))
        e = np.zeros(4)
        e[j] = h
        forces_from_input(e[0], e[1], e[2], e[3], k, col)
        for i in range(4):
            moved[i] = target[i] + col[i]
        clip_rotor_forces(moved, p.min_rotor_thrust, ceiling)
        for i in range(4):
            col[i] = (moved[i] - clipped[i]) / h
        _mix(col, k, out)
        for i in range(4):
            g[i, j] = out[i]
    x = x0.copy()
    t = np.zeros((12, 16))
    for i in range(12):
        t[i, i] = 1.0
    xs = np.empty(12)
    ts = np.empty((12, 16))
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    d1 = np.empty((12, 16))
    d2 = np.empty((12, 16))
    d3 = np.empty((12, 16))
    d4 = np.empty((12, 16))
    u1, u2, u3, u4 = ua[0], ua[1], ua[2], ua[3]
    for _ in range(n_sub):
        _paper_tangent_derivative(x, t, u1, u2, u3, u4, p, k1, d1)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k1[i]
            for j in range(16):
                ts[i, j] = t[i, j] + 0.5 * dt * d1[i, j]
        _paper_tangent_derivative(xs, ts, u1, u2, u3, u4, p, k2, d2)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k2[i]
            for j in range(16):
                ts[i, j] = t[i, j] + 0.5 * dt * d2[i, j]
        _paper_tangent_derivative(xs, ts, u1, u2, u3, u4, p, k3, d3)
        for i in range(12):
            xs[i] = x[i] + dt * k3[i]
            for j in range(16):
                ts[i, j] = t[i, j] + dt * d3[i, j]
        _paper_tangent_derivative(xs, ts, u1, u2, u3, u4, p, k4, d4)
        for i in range(12):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            for j in range(16):
                t[i, j] += dt / 6.0 * (d1[i, j] + 2.0 * d2[i, j] + 2.0 * d3[i, j] + d4[i, j])
    # columns 12..15 are with respect to the applied input: chain through the rotor limits
    for i in range(12):
        for j in range(4):
            col[j] = t[i, 12 + j]
        for j in range(4):
            s = 0.0
            for q in range(4):
                s += col[q] * g[q, j]
            tangent[i, 12 + j] = s
        for j in range(12):
            tangent[i, j] = t[i, j]


# ---- the cascade's Jacobian, block by block

#: The blocks' leaf kernels allocate nothing and take whole bundles: compiled without
#: numba's reference counting, a call does not pay an atomic increment and decrement per
#: array inside the bundle (about half of the linearization's time, measured).
_LEAF: dict[str, Any] = {"cache": True, "nogil": True, "_nrt": False}


@numba.njit(cache=True, nogil=True, inline="always")
def _fd_step(v):  # type: ignore[no-untyped-def]
    return 1e-6 * max(1.0, abs(v))


@numba.njit(cache=True, nogil=True, inline="always")
def _axpy(a, x, y):  # type: ignore[no-untyped-def]
    """y += a x, in place, without a temporary."""
    if a != 0.0:
        for j in range(y.shape[0]):
            y[j] += a * x[j]


@numba.njit(cache=True, nogil=True, inline="always")
def _matmul_add(a, b, out):  # type: ignore[no-untyped-def]
    """out += a b for small matrices, without a BLAS call."""
    for i in range(a.shape[0]):
        for q in range(a.shape[1]):
            _axpy(a[i, q], b[q], out[i])


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _law_command(law, cs, base, k, err, err_rate, table, col, lim):  # type: ignore[no-untyped-def]
    """:func:`~quadilc.control.loop_laws.law_command` as a call. The MPC's is inlined where
    it is called (docs/architecture.md, "Calls"), which made the cascade's step faster and
    this linearization slower (44 against 37 ms at 2k samples, measured)."""
    return law_command(law, cs, base, k, err, err_rate, table, col, lim)


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _axis_command(law, c, cs, cs0, axis, k, inp, correct, cmd_lim, out):  # type: ignore[no-untyped-def]
    """One axis law's estimate and command exactly as the cascade's step runs them, from the
    recorded slots ``cs0`` with the carried slots replaced by ``inp``'s. Position axis
    (``att`` False): ``inp`` = [position, rate, 3 slots], ``out[0]`` the unclipped command;
    attitude axis: [angle, rate, commanded angle, 3 slots, thrust (read with a dynamic
    authority only)], ``out[0]`` the command after the braking guard and the limits. Then
    ``out[1:]`` = the axis's four slots. ``axis`` = (its first slot, axis index, attitude?);
    ``cmd_lim`` (2,) the attitude command's limits (:func:`_command_limits`)."""
    base, ax, att = axis
    for i in range(4):
        cs[base + i] = cs0[base + i]
    tb = c.tables
    off = 3 if att else 2
    for i in range(3):
        cs[base + i] = inp[off + i]
    if att:
        lim = c.attitude_limits[ax]
        err = _wrap(inp[0] - inp[2])
        err_rate = inp[1] - tb.attitude[k, 3 + ax]
        if correct:
            law_estimate(law, cs, base, inp[0], inp[1], lim)
        a, _ = _law_command(law, cs, base, k, err, err_rate, tb.attitude, 6 + ax, cmd_lim)
        if ax < 2:
            a = braking_guard(a, inp[0], inp[1], c.brake_angle, c.brake_gains)
        a = min(cmd_lim[1], max(cmd_lim[0], a))
    else:
        lim = c.position_limits[ax]
        err = inp[0] - tb.position[k, ax]
        err_rate = inp[1] - tb.velocity[k, ax]
        if correct:
            law_estimate(law, cs, base, inp[0], inp[1], lim)
        a, _ = _law_command(law, cs, base, k, err, err_rate, tb.acceleration, ax, lim)
    out[0] = a
    for i in range(4):
        out[1 + i] = cs[base + i]


@numba.njit(cache=True, nogil=True)
def _command_limits(c, ax, att, inp):  # type: ignore[no-untyped-def]
    """The bounds (2,) on an axis's command: with a dynamic authority, the attitude's at the
    thrust ``inp[6]`` (:func:`~quadilc.control.cascade.attitude_limits_at`)."""
    if not att:
        return c.position_limits[ax]
    if c.dynamic_authority[0] > 0.0:
        return attitude_limits_at(c, inp[6])[ax]
    return c.attitude_limits[ax]


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _axis_predict(law, cs, base, inp, out):  # type: ignore[no-untyped-def]
    """One axis law's prediction from ``inp`` = [its four slots after the command, position,
    rate, applied acceleration]: ``out`` = its three carried slots."""
    for i in range(4):
        cs[base + i] = inp[i]
    law_predict(law, cs, base, inp[4], inp[5], inp[6])
    for i in range(3):
        out[i] = cs[base + i]


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _axis_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
    """The axis command's base value and its partial derivatives (5, inputs) by finite
    differences of :func:`_axis_command`; ``out`` as :func:`_mpc_axis_blocks`' (the
    limits at a perturbed thrust are the caller's, along their slope)."""
    cmd_out, d_cmd, work = out
    att = axis[2]
    dynamic = att and c.dynamic_authority[0] > 0.0
    n_in = (7 if dynamic else 6) if att else 5
    lim, lim_slope = work[0, :2], work[1, :2]
    inp, res, lim_h = work[13], work[14, :5], work[15, :2]
    _axis_command(law, c, cs, cs0, axis, k, cmd_in, correct, lim, cmd_out)
    for j in range(n_in):
        for i in range(n_in):
            inp[i] = cmd_in[i]
        h = _fd_step(inp[j])
        inp[j] += h
        for i in range(2):
            lim_h[i] = lim[i] + (lim_slope[i] * h if j == 6 else 0.0)
        _axis_command(law, c, cs, cs0, axis, k, inp, correct, lim_h, res)
        for i in range(5):
            d_cmd[i, j] = (res[i] - cmd_out[i]) / h


#: Relative change of an MPC axis's inputs over which its QP's active set must hold for
#: the exact fixed-set derivative to be used; with a change of the set (a kink of the
#: move) closer than that, the axis is differenced by re-solving instead and sees the
#: one-sided slope. Ten times the finite-difference step: such a perturbation keeps the set.
_KINK_STEP = 1e-5


@numba.njit(cache=True, nogil=True, inline="always")
def _clip_slope(v, lo, hi, g):  # type: ignore[no-untyped-def]
    """The slope of ``min(hi, max(lo, v))`` along a change of ``v`` at rate ``g``: ``g``
    inside, 0 beyond a bound, and at a bound the one-sided slope a positive change sees
    (as finite differences and the clips elsewhere)."""
    if lo < v < hi:
        return g
    if v == hi and g < 0.0:
        return g
    if v == lo and g > 0.0:
        return g
    return 0.0


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _estimate_jacobian(mpc, inp, off, lim, correct, d_est):  # type: ignore[no-untyped-def]
    """The MPC estimate's exact partials (its ``law_estimate``): ``d_est`` (3, 7), the
    three carried slots after the estimate against the axis command's inputs ``inp``
    (measured pair first, the three slots from ``off``). The estimate
    ``d̂ + K b⁺·([pos, rate] − prediction)`` (``mpc.update_disturbance_estimate``) is
    affine, then bounded to half the command range (``mpc._bounded``); the predictions
    pass through."""
    for i in range(3):
        for j in range(7):
            d_est[i, j] = 0.0
        d_est[i, off + i] = 1.0
    if not correct:
        return
    gain = mpc.scalars[2]
    g_pos, g_rate = gain * mpc.est_bpinv[0], gain * mpc.est_bpinv[1]
    v = inp[off] + g_pos * (inp[0] - inp[off + 1]) + g_rate * (inp[1] - inp[off + 2])
    span = 0.5 * max(abs(lim[0]), abs(lim[1]))
    d_est[0, 0] = _clip_slope(v, -span, span, g_pos)
    d_est[0, 1] = _clip_slope(v, -span, span, g_rate)
    d_est[0, off] = _clip_slope(v, -span, span, 1.0)
    d_est[0, off + 1] = _clip_slope(v, -span, span, -g_pos)
    d_est[0, off + 2] = _clip_slope(v, -span, span, -g_rate)


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _mpc_axis_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
    """:func:`_axis_blocks` for an MPC axis with one QP solve instead of one per input.

    The move's derivative comes from the QP's active set (:func:`~quadilc.control.mpc.
    axis_mpc_gradient`, exact), the braking guard's and the limits' exactly (one-sided at
    a bound, as finite differences see it), the estimate's too (:func:`_estimate_jacobian`).
    ``out`` = (``cmd_out``, ``d_cmd``, ``work``): ``work`` (16, 7) scratch whose rows 0 and 1
    hold the command's limits (2,) and their derivative in the thrust, from the caller.
    Returns False where the active set is at a kink (or the QP failed): the caller then
    differences the axis with a re-solve per input (:func:`_axis_blocks`), the one-sided
    slope."""
    cmd_out, d_cmd, work = out
    base, ax, att = axis
    dynamic = att and c.dynamic_authority[0] > 0.0
    n_in = (7 if dynamic else 6) if att else 5
    lim, lim_slope = work[0, :2], work[1, :2]
    grad, steps = work[2, :5], work[3, :5]
    d_est, d_lim, d_move, d_law = work[6:9], work[9:11], work[11], work[12]
    _axis_command(law, c, cs, cs0, axis, k, cmd_in, correct, lim, cmd_out)
    for i in range(5):
        grad[i] = 0.0  # the move against (error, error rate, d̂, lower, upper limit)
    solved = k % law.every == 0
    scale = 1.0
    for i in range(n_in):
        scale = max(scale, abs(cmd_in[i]))
    for i in range(5):
        steps[i] = _KINK_STEP * scale
    if solved and not axis_mpc_gradient(law.mpc, steps, grad):
        return False
    off = 3 if att else 2
    lim_est = c.attitude_limits[ax] if att else c.position_limits[ax]
    for j in range(7):
        for i in range(2):
            d_lim[i, j] = lim_slope[i] if dynamic and j == 6 else 0.0
        d_move[j] = 0.0
        d_law[j] = 0.0
    _estimate_jacobian(law.mpc, cmd_in, off, lim_est, correct, d_est)
    # the law's command is table − d̂ + move (mpc._mpc_command); the move is held between
    # solves
    for j in range(n_in):
        de = (1.0 if j == 0 else 0.0) - (1.0 if att and j == 2 else 0.0)
        dv = 1.0 if j == 1 else 0.0
        if solved:
            d_move[j] = (grad[0] * de + grad[1] * dv + grad[2] * d_est[0, j]
                         + grad[3] * d_lim[0, j] + grad[4] * d_lim[1, j])
        d_law[j] = d_move[j] - d_est[0, j]
    if att:
        # the braking guard and the limits (_axis_command), differentiated exactly; at a
        # bound the one-sided slope that a positive change sees, as the clips elsewhere
        a = c.tables.attitude[k, 6 + ax] - cmd_out[1] + cmd_out[4]  # table − d̂ + move
        d_ang, d_rate = 0.0, 0.0
        if ax < 2:
            w2, tau = c.brake_gains
            pred = cmd_in[0] + tau * cmd_in[1]
            a = braking_guard(a, cmd_in[0], cmd_in[1], c.brake_angle, c.brake_gains)
            if pred > c.brake_angle or pred < -c.brake_angle:
                d_ang, d_rate = -w2, -w2 * tau
        inside = 1.0 if lim[0] <= a < lim[1] else 0.0
        below = 1.0 if a < lim[0] else 0.0
        above = 1.0 if a > lim[1] else 0.0
        for j in range(n_in):
            d_cmd[0, j] = (inside * (d_law[j] + (d_ang if j == 0 else 0.0)
                                     + (d_rate if j == 1 else 0.0))
                           + below * d_lim[0, j] + above * d_lim[1, j])
    else:
        for j in range(n_in):
            d_cmd[0, j] = d_law[j]
    for j in range(n_in):
        for i in range(3):
            d_cmd[1 + i, j] = d_est[i, j]
        d_cmd[4, j] = d_move[j]
    return True


#: numba options of the overloads below (cached like every kernel)
_CACHED: dict[str, Any] = {"cache": True}


def _law_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
    """An axis command's value and partials (as :func:`_axis_blocks`, ``out`` as
    :func:`_mpc_axis_blocks`'): with one QP solve for an MPC axis, by differencing for any
    other law (chosen by numba from the law's type)."""
    raise NotImplementedError("compiled only")


@overload(_law_blocks, jit_options={**_CACHED, "_nrt": False},  # type: ignore[typeddict-item]
          strict=False)
def _law_blocks_impl(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
    if isinstance(law, types.BaseNamedTuple) and getattr(law, "instance_class", None) is MPCLaw:
        def mpc(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
            if not _mpc_axis_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out):
                _axis_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out)
        return mpc

    def generic(law, c, cs, cs0, axis, k, cmd_in, correct, out):  # type: ignore[no-untyped-def]
        _axis_blocks(law, c, cs, cs0, axis, k, cmd_in, correct, out)
    return generic


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _predict_blocks(law, cs, base, pred_in, d_pred, work):  # type: ignore[no-untyped-def]
    """Partial derivatives (3, 7) of :func:`_axis_predict` by finite differences (``work``
    (3, 7) scratch)."""
    inp, ref, out = work[0], work[1], work[2]
    _axis_predict(law, cs, base, pred_in, ref)
    for j in range(7):
        for i in range(7):
            inp[i] = pred_in[i]
        h = _fd_step(inp[j])
        inp[j] += h
        _axis_predict(law, cs, base, inp, out)
        for i in range(3):
            d_pred[i, j] = (out[i] - ref[i]) / h


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _mpc_predict_blocks(mpc, d_pred):  # type: ignore[no-untyped-def]
    """The MPC prediction's exact partials (3, 7) (as :func:`_predict_blocks`): d̂ passes
    through; ``[position, rate]`` ← ``est_a [pos, rate] + est_b (applied + d̂)``
    (``mpc.predict_one_step``), affine with constant slopes."""
    for i in range(3):
        for j in range(7):
            d_pred[i, j] = 0.0
    d_pred[0, 0] = 1.0
    for i in range(2):
        d_pred[1 + i, 0] = mpc.est_b[i]
        d_pred[1 + i, 4] = mpc.est_a[i, 0]
        d_pred[1 + i, 5] = mpc.est_a[i, 1]
        d_pred[1 + i, 6] = mpc.est_b[i]


def _prediction_blocks(law, cs, base, pred_in, d_pred, work):  # type: ignore[no-untyped-def]
    """An axis prediction's partials (3, 7) (as :func:`_predict_blocks`): exact for an MPC
    axis, by differencing for any other law (chosen by numba from the law's type)."""
    raise NotImplementedError("compiled only")


@overload(_prediction_blocks, jit_options={**_CACHED, "_nrt": False},  # type: ignore[typeddict-item]
          strict=False)
def _prediction_blocks_impl(law, cs, base, pred_in, d_pred, work):  # type: ignore[no-untyped-def]
    if isinstance(law, types.BaseNamedTuple) and getattr(law, "instance_class", None) is MPCLaw:
        def mpc(law, cs, base, pred_in, d_pred, work):  # type: ignore[no-untyped-def]
            _mpc_predict_blocks(law.mpc, d_pred)
        return mpc

    def generic(law, cs, base, pred_in, d_pred, work):  # type: ignore[no-untyped-def]
        _predict_blocks(law, cs, base, pred_in, d_pred, work)
    return generic


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _invert(c, k, a_cmd, psi_meas, out):  # type: ignore[no-untyped-def]
    """The cascade's exact inversion with its tilt guard: ``out`` = [thrust, commanded roll,
    commanded pitch, the vertical acceleration commanded after the guard], at the measured
    yaw ``psi_meas`` (rad) or the reference's (``c.invert_at_measured_yaw``)."""
    mass, g = c.mass, c.gravity
    psi_d = psi_meas if c.invert_at_measured_yaw else c.tables.attitude[k, 2]
    fx, fy, fz = mass * a_cmd[0], mass * a_cmd[1], mass * (a_cmd[2] + g)
    out[3] = a_cmd[2]
    fz_guarded = guarded_vertical_force(fz, math.sqrt(fx * fx + fy * fy), c.tilt_guard_cot,
                                        mass * g)
    if fz_guarded != fz:
        fz = fz_guarded
        out[3] = fz / mass - g
    thrust = math.sqrt(fx * fx + fy * fy + fz * fz)
    nx, ny, nz = fx / thrust, fy / thrust, fz / thrust
    sp, cp = math.sin(psi_d), math.cos(psi_d)
    tilt = c.max_tilt
    out[0] = thrust
    out[1] = min(tilt, max(-tilt, math.asin(min(1.0, max(-1.0, nx * sp - ny * cp)))))
    out[2] = min(tilt, max(-tilt, math.atan2(nx * cp + ny * sp, nz)))


@numba.njit(**_LEAF)  # type: ignore[call-overload]
def _moments(c, inp, u, out):  # type: ignore[no-untyped-def]
    """Moments with the gyroscopic terms compensated, then the priority allocation, from
    ``inp`` = [thrust, 3 angular accelerations, 3 body rates]: the command into ``out``."""
    ix, iy, iz, arm = c.Ix, c.Iy, c.Iz, c.arm_length
    p_r, q_r, r_r = inp[4], inp[5], inp[6]
    u[0] = inp[0]
    u[1] = (ix * inp[1] - (iy - iz) * q_r * r_r) / arm
    u[2] = (iy * inp[2] - (iz - ix) * p_r * r_r) / arm
    u[3] = iz * inp[3] - (ix - iy) * q_r * p_r
    allocate_with_priority(u, c.yaw_moment_coefficient, c.min_rotor_thrust,
                           c.max_rotor_thrust, out)


@numba.njit(cache=True, nogil=True)
def _cascade_jacobian(c, k, x0, cs0, ff0, carried, slot_of, cs, u_base, jac):  # type: ignore[no-untyped-def]
    """The cascade's step Jacobian (as :func:`_controller_jacobian`) by the chain rule over
    its blocks: each axis law's estimate, command and prediction (exactly for an MPC axis,
    else by finite differences of its own few inputs: its measured pair, its carried slots,
    a commanded angle), the inversion and the allocation by finite differences of theirs,
    the clipping of the feedforward and the predictions' applied accelerations exactly.
    ``slot_of[i]`` is the column of ``z`` of controller-state entry ``i`` (−1: not
    carried)."""
    nc = carried.shape[0]
    n = 12 + nc
    m = ff0.shape[0]
    nz = n + m
    for i in range(cs0.shape[0]):
        cs[i] = cs0[i]
    correct = cs0[CS_STARTED] != 0.0
    pos_law, att_law = c.position, c.attitude
    ix, iy, iz, arm, g = c.Ix, c.Iy, c.Iz, c.arm_length, c.gravity
    p_r, q_r, r_r = x0[9], x0[10], x0[11]
    # ---- position loop: command and its partials; the gradient of each input
    dynamic = c.dynamic_authority[0] > 0.0
    cmd_in = np.empty(7)
    pos_cmd = np.empty((3, 5))
    d_pos = np.zeros((3, 5, 7))
    a_cmd = np.empty(3)
    g_acmd = np.zeros((3, nz))
    g_pos_post = np.zeros((3, 4, nz))  # the slots after the command
    rows = np.zeros((7, nz))
    law_work = np.zeros((16, 7))
    for ax in range(3):
        base = CS_POS + AXIS_SLOTS * ax
        cmd_in[0] = x0[ax]
        cmd_in[1] = x0[6 + ax]
        for i in range(3):
            cmd_in[2 + i] = cs0[base + i]
        law_work[0, :2] = c.position_limits[ax]
        law_work[1, :2] = 0.0
        _law_blocks(pos_law, c, cs, cs0, (base, ax, False), k, cmd_in, correct,
                    (pos_cmd[ax], d_pos[ax], law_work))
        rows[:, :] = 0.0
        rows[0, ax] = 1.0
        rows[1, 6 + ax] = 1.0
        for s in range(3):
            col = slot_of[base + s]
            if col >= 0:
                rows[2 + s, col] = 1.0
        for o in range(4):
            for i in range(5):
                if d_pos[ax, 1 + o, i] != 0.0:
                    _axpy(d_pos[ax, 1 + o, i], rows[i], g_pos_post[ax, o])
        lim = c.position_limits[ax]
        a = pos_cmd[ax, 0] + ff0[ax]
        a_cmd[ax] = min(lim[1], max(lim[0], a))
        # the clip's one-sided slope, as finite differences of the whole step see it (a
        # command exactly at its lower bound moves with an increase)
        h = 1e-6
        slope = (min(lim[1], max(lim[0], a + h)) - a_cmd[ax]) / h
        if slope != 0.0:
            for i in range(5):
                _axpy(slope * d_pos[ax, 0, i], rows[i], g_acmd[ax])
            g_acmd[ax, n + ax] += slope
    # ---- inversion
    inv = np.empty(4)
    _invert(c, k, a_cmd, x0[5], inv)
    out = np.empty(4)
    pert = np.empty(3)
    d_inv = np.empty((4, 3))
    for j in range(3):
        for i in range(3):
            pert[i] = a_cmd[i]
        h = _fd_step(pert[j])
        pert[j] += h
        _invert(c, k, pert, x0[5], out)
        for i in range(4):
            d_inv[i, j] = (out[i] - inv[i]) / h
    g_inv = np.zeros((4, nz))
    _matmul_add(d_inv, g_acmd, g_inv)
    if c.invert_at_measured_yaw:
        # the commanded roll and pitch turn with the measured yaw (state column 5)
        h = _fd_step(x0[5])
        _invert(c, k, a_cmd, x0[5] + h, out)
        for i in range(4):
            g_inv[i, 5] += (out[i] - inv[i]) / h
    # the predictions see the vertical command after the tilt guard
    a_cmd[2] = inv[3]
    g_acmd[2, :] = g_inv[3]
    # ---- attitude loop
    att_cmd = np.empty((3, 5))
    d_att = np.zeros((3, 5, 7))
    alpha = np.empty(3)
    g_alpha = np.zeros((3, nz))
    g_att_post = np.zeros((3, 4, nz))
    for ax in range(3):
        base = CS_ATT + AXIS_SLOTS * ax
        cmd_in[0] = x0[3 + ax]
        cmd_in[1] = x0[9 + ax]
        cmd_in[2] = inv[1 + ax] if ax < 2 else c.tables.attitude[k, 2]
        for i in range(3):
            cmd_in[3 + i] = cs0[base + i]
        cmd_in[6] = inv[0]
        # the command's limits and, with a dynamic authority, their slope in the thrust
        lim = _command_limits(c, ax, True, cmd_in)
        law_work[0, :2] = lim
        law_work[1, :2] = 0.0
        if dynamic:
            thrust = cmd_in[6]
            h = _fd_step(thrust)
            cmd_in[6] = thrust + h
            law_work[1, :2] = (_command_limits(c, ax, True, cmd_in) - lim) / h
            cmd_in[6] = thrust
        _law_blocks(att_law, c, cs, cs0, (base, ax, True), k, cmd_in, correct,
                    (att_cmd[ax], d_att[ax], law_work))
        rows[:, :] = 0.0
        rows[0, 3 + ax] = 1.0
        rows[1, 9 + ax] = 1.0
        if ax < 2:
            rows[2, :] = g_inv[1 + ax]
        for s in range(3):
            col = slot_of[base + s]
            if col >= 0:
                rows[3 + s, col] = 1.0
        n_in = 6
        if dynamic:
            rows[6, :] = g_inv[0]
            n_in = 7
        for o in range(4):
            for i in range(n_in):
                if d_att[ax, 1 + o, i] != 0.0:
                    _axpy(d_att[ax, 1 + o, i], rows[i], g_att_post[ax, o])
        for i in range(n_in):
            _axpy(d_att[ax, 0, i], rows[i], g_alpha[ax])
        alpha[ax] = att_cmd[ax, 0]
        if c.moment_feedforward:
            alpha[ax] += ff0[3 + ax]
            g_alpha[ax, n + 3 + ax] += 1.0
    # ---- moments and allocation
    mom_in = np.empty(7)
    mom_in[0] = inv[0]
    for ax in range(3):
        mom_in[1 + ax] = alpha[ax]
        mom_in[4 + ax] = x0[9 + ax]
    work = np.empty(4)
    _moments(c, mom_in, work, u_base)
    inp = np.empty(7)
    d_mom = np.empty((4, 7))
    for j in range(7):
        for i in range(7):
            inp[i] = mom_in[i]
        h = _fd_step(inp[j])
        inp[j] += h
        _moments(c, inp, work, out)
        for i in range(4):
            d_mom[i, j] = (out[i] - u_base[i]) / h
    g_mom = np.zeros((7, nz))
    g_mom[0, :] = g_inv[0]
    for ax in range(3):
        g_mom[1 + ax, :] = g_alpha[ax]
        g_mom[4 + ax, 9 + ax] = 1.0
    g_u = np.zeros((4, nz))
    _matmul_add(d_mom, g_mom, g_u)
    for i in range(4):
        for j in range(nz):
            jac[i, j] = g_u[i, j]
    # ---- the predictions, with the accelerations actually applied
    thrust = inv[0]
    scale = u_base[0] / thrust
    g_scale = np.empty(nz)
    for j in range(nz):
        g_scale[j] = (g_u[0, j] - scale * g_inv[0, j]) / thrust
    g_app = np.empty(nz)
    pred_in = np.empty(7)
    d_pred = np.empty((3, 7))
    pred_work = np.empty((3, 7))
    prow = np.zeros((7, nz))
    for loop in range(2):
        for ax in range(3):
            if loop == 0:
                base = CS_POS + AXIS_SLOTS * ax
                law_cmd = pos_cmd
                post = g_pos_post
                pos_i, rate_i = ax, 6 + ax
                applied = scale * a_cmd[ax] + ((scale - 1.0) * g if ax == 2 else 0.0)
                g_app[:] = 0.0
                _axpy(a_cmd[ax] + (g if ax == 2 else 0.0), g_scale, g_app)
                _axpy(scale, g_acmd[ax], g_app)
            else:
                base = CS_ATT + AXIS_SLOTS * ax
                law_cmd = att_cmd
                post = g_att_post
                pos_i, rate_i = 3 + ax, 9 + ax
                g_app[:] = 0.0
                if ax == 0:
                    applied = (u_base[1] * arm + (iy - iz) * q_r * r_r) / ix
                    _axpy(arm / ix, g_u[1], g_app)
                    g_app[10] += (iy - iz) * r_r / ix
                    g_app[11] += (iy - iz) * q_r / ix
                elif ax == 1:
                    applied = (u_base[2] * arm + (iz - ix) * p_r * r_r) / iy
                    _axpy(arm / iy, g_u[2], g_app)
                    g_app[9] += (iz - ix) * r_r / iy
                    g_app[11] += (iz - ix) * p_r / iy
                else:
                    applied = (u_base[3] + (ix - iy) * q_r * p_r) / iz
                    _axpy(1.0 / iz, g_u[3], g_app)
                    g_app[10] += (ix - iy) * p_r / iz
                    g_app[9] += (ix - iy) * q_r / iz
            for i in range(4):
                pred_in[i] = law_cmd[ax, 1 + i]
            pred_in[4] = x0[pos_i]
            pred_in[5] = x0[rate_i]
            pred_in[6] = applied
            if loop == 0:
                _prediction_blocks(pos_law, cs, base, pred_in, d_pred, pred_work)
            else:
                _prediction_blocks(att_law, cs, base, pred_in, d_pred, pred_work)
            prow[:, :] = 0.0
            for i in range(4):
                prow[i, :] = post[ax, i]
            prow[4, pos_i] = 1.0
            prow[5, rate_i] = 1.0
            prow[6, :] = g_app
            for s in range(3):
                col = slot_of[base + s]
                if col >= 0:
                    r = 4 + col - 12
                    for j in range(nz):
                        v = 0.0
                        for i in range(7):
                            v += d_pred[s, i] * prow[i, j]
                        jac[r, j] = v

def _plant_tangent(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent):  # type: ignore[no-untyped-def]
    """The model plant's Jacobian (12, 16) over one period with respect to its 12-state and
    the command, into ``tangent``: exact for the paper model without motor lag, by finite
    differences for any other plant bundle (chosen by numba from the bundle's type)."""
    raise NotImplementedError("compiled only")


@overload(_plant_tangent, jit_options=_CACHED, strict=False)  # type: ignore[arg-type]
def _plant_tangent_impl(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent):  # type: ignore[no-untyped-def]
    if (isinstance(plant, types.BaseNamedTuple)
            and getattr(plant, "instance_class", None) is PaperPlant):
        def paper(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent):  # type: ignore[no-untyped-def]
            if plant.motor_time_constant > 0.0:
                _plant_jacobian_fd(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent)
            else:
                _paper_jacobian(plant, x0, u0, ceiling, dt, n_sub, tangent)
        return paper

    def generic(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent):  # type: ignore[no-untyped-def]
        _plant_jacobian_fd(plant, x0, u0, ceiling, dt, n_sub, d_zero, tangent)
    return generic



@numba.njit(cache=True, nogil=True, inline="always")
def _blocks_apply(structured, x0):  # type: ignore[no-untyped-def]
    """Whether the cascade's step Jacobian is taken block by block at measured state
    ``x0`` (12): a ``structured`` layout and a finite state."""
    if not structured:
        return False
    for i in range(12):
        if not math.isfinite(x0[i]):
            return False
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _period_jacobian(k, x0, u_base, period, d_zero, tangent, jac, nc, a_out, b_out):  # type: ignore[no-untyped-def]
    """Sample ``k``'s rows of ``a_out``, ``b_out``: the chain of the controller step's
    Jacobian ``jac`` (4 + nc, n + m), whose unperturbed command ``u_base`` (4) is the
    model plant's input, and the plant's over ``period`` (:func:`_plant_tangent` about the
    measured state ``x0`` (12), into ``tangent``)."""
    plant, ceiling, dt, n_sub = period
    n = 12 + nc
    m = jac.shape[1] - n
    _plant_tangent(plant, x0, u_base, ceiling, dt, n_sub, d_zero, tangent)
    for i in range(12):
        for j in range(n + m):
            s = 0.0
            for q in range(4):
                s += tangent[i, 12 + q] * jac[q, j]
            if j < 12:
                a_out[k, i, j] = tangent[i, j] + s
            elif j < n:
                a_out[k, i, j] = s
            else:
                b_out[k, i, j - n] = s
    for i in range(nc):
        for j in range(n + m):
            if j < n:
                a_out[k, 12 + i, j] = jac[4 + i, j]
            else:
                b_out[k, 12 + i, j - n] = jac[4 + i, j]


@numba.njit(cache=True, nogil=True)
def _linearize_blocks(lo, hi, trajectory, layout, ctrl, period, a_out, b_out):  # type: ignore[no-untyped-def]
    """The Jacobians of samples ``lo`` on of ``trajectory`` = (measured states, controller
    states, feedforward) into ``a_out``, ``b_out``, the cascade's step block by block
    (:func:`_cascade_jacobian`), while its blocks apply (:func:`_blocks_apply`); returns
    the first sample they do not apply at (``hi`` when they apply up to ``hi``). ``layout``
    = (carried, slot_of, structured); the model plant's ``period`` = (plant bundle, rotor
    ceiling N, RK4 step s, steps per period). Runs without the GIL: threads take disjoint
    ranges, each with its own ``ctrl``, whose work arrays every step overwrites.

    The period is the controller's step then the model plant's period, so its Jacobian is
    the chain of theirs: the controller's block by block (or, by
    :func:`_linearize_differenced`, by n + F + 1 finite-difference steps), the plant's
    exactly by the RK4 tangent for the paper model (else by 17 finite-difference periods),
    instead of n + F + 1 finite-difference runs of the whole period.
    """
    states, cstates, ffs = trajectory
    carried, slot_of, structured = layout
    nc = carried.shape[0]
    d_zero = np.zeros((2 * period[3] + 1, 6))
    cs = np.empty(cstates.shape[1])
    u_base = np.empty(4)
    jac = np.empty((4 + nc, 12 + nc + ffs.shape[1]))
    tangent = np.empty((12, 16))
    for k in range(lo, hi):
        if not _blocks_apply(structured, states[k]):
            return k
        _cascade_jacobian(ctrl, k, states[k], cstates[k], ffs[k], carried, slot_of, cs, u_base,
                          jac)
        _period_jacobian(k, states[k], u_base, period, d_zero, tangent, jac, nc, a_out, b_out)
    return hi


@numba.njit(cache=True, nogil=True)
def _linearize_differenced(lo, hi, trajectory, layout, ctrl, period, a_out, b_out,  # type: ignore[no-untyped-def]
                           blocks):
    """As :func:`_linearize_blocks`, the controller's step by finite differences
    (:func:`_controller_jacobian`), from ``lo`` on while the blocks do not apply (or up to
    ``hi`` unless ``blocks``, for a controller that has none); returns where it stopped."""
    states, cstates, ffs = trajectory
    carried, structured = layout[0], layout[2]
    nc = carried.shape[0]
    m = ffs.shape[1]
    d_zero = np.zeros((2 * period[3] + 1, 6))
    x = np.empty(12)
    cs = np.empty(cstates.shape[1])
    ff = np.empty(m)
    u = np.empty(4)
    u_base = np.empty(4)
    jac = np.empty((4 + nc, 12 + nc + m))
    tangent = np.empty((12, 16))
    work = (x, cs, ff, u, u_base)
    for k in range(lo, hi):
        if blocks and _blocks_apply(structured, states[k]):
            return k
        _controller_jacobian(ctrl, k, (states[k], cstates[k], ffs[k]), carried, work, jac)
        _period_jacobian(k, states[k], u_base, period, d_zero, tangent, jac, nc, a_out, b_out)
    return hi


def _linearize_range(lo: int, hi: int, trajectory, layout, ctrl, period,  # type: ignore[no-untyped-def]
                     a_out: np.ndarray, b_out: np.ndarray) -> None:
    """The Jacobians of samples ``lo .. hi − 1`` (as :func:`_linearize_blocks`), in order.

    The cascade's blocks and the finite differences of the whole step are two kernels,
    each sample taken by the one that applies, in sample order (the MPC's warm starts carry
    from sample to sample). Compiled together, every linearization of a cascade would
    compile the whole controller step into its kernel for samples it almost never meets
    (a non-finite state), and numba compiles a kernel's callees into each kernel above it
    again (docs/architecture.md, "Compile time"); apart, the differenced one is compiled
    the first time a sample needs it.
    """
    blocks = isinstance(ctrl, CascadeData)
    k = lo
    while k < hi:
        if blocks:
            k = _linearize_blocks(k, hi, trajectory, layout, ctrl, period, a_out, b_out)
        if k < hi:
            k = _linearize_differenced(k, hi, trajectory, layout, ctrl, period, a_out, b_out,
                                       blocks)


def read_only(a: np.ndarray, dtype: Any = None) -> np.ndarray:
    """``a`` as a C-contiguous, read-only array (a view when it already is contiguous).

    numba compiles a kernel once per argument type, and a read-only array is another type
    than a writable one: a trajectory a rehearsal froze and one a trial recorded would
    each compile the whole linearization (about a minute). The kernels only read these
    inputs, so every caller passes them read-only, and one specialization serves both.
    """
    view = np.ascontiguousarray(a, dtype=dtype).view()
    view.flags.writeable = False
    return view


def linearize_closed_loop(controller, states: np.ndarray, cstates: np.ndarray,  # type: ignore[no-untyped-def]
                          feedforward: np.ndarray, plant_substeps: int = 10,
                          plant: object = None, reuse: bool = True) -> LTVModel:
    """Jacobians of one closed-loop period of ``controller`` and its model along a trial.

    ``controller`` is a compiled feedback controller (``bundle``, ``model``,
    ``carried_state``, ``control_period``; :class:`~quadilc.control.controllers.
    FeedbackController`). ``states`` (N, 12) and ``cstates`` (N, C) are the measured plant
    state and the controller state before each step, ``feedforward`` (N, F) the learned
    input that was applied. Held moves of loops that run less often than every period are
    held at their recorded values (a time-varying model of a multi-rate loop is exact in
    that sense). ``plant`` is the model plant's kernel bundle (default: the paper model of
    ``controller.model`` without motor lag).

    With ``reuse``, the model of an earlier call for the same controller, plant and layout
    is returned (the same object, so its factorizations come with it) when it predicts this
    trajectory from its own to within :data:`REUSE_TOLERANCE` (:func:`_still_valid`,
    docs/architecture.md "Reuse between trials"); :func:`forget` drops what is kept.
    """
    model = replace(controller.model, motor_time_constant=0.0)
    carried = controller.carried_state
    dt = controller.control_period / plant_substeps
    cstates = read_only(cstates)
    slot_of = np.full(cstates.shape[1], -1, dtype=np.int64)
    slot_of[carried] = 12 + np.arange(len(carried))
    bundle = controller.bundle
    # the blocks cover the cascade's moment output without a drag model (the inversion at
    # either yaw); any other option is differenced whole (exact)
    structured = (isinstance(bundle, CascadeData) and bundle.output == OUTPUT_MOMENTS
                  and not np.any(bundle.drag)
                  and cstates.shape[1] == CONTROLLER_STATE_SIZE
                  and np.array_equal(carried, CARRIED_STATE))
    trajectory = (read_only(states), cstates, read_only(feedforward))
    layout = (carried, slot_of, structured)
    period = (paper_plant(model) if plant is None else plant,
              float(model.max_rotor_thrust), dt, plant_substeps)
    kept = _kept_for(controller) if reuse else []
    found = _still_valid(kept, bundle, trajectory, layout, period, _learned(controller, states))
    if found is not None:
        return found
    lin = _linearized(trajectory, layout, bundle, period)
    if reuse:
        # most recent first; the oldest dropped (each model is N·n² doubles: 1.4 GB at 200k)
        copied = (np.array(trajectory[0]), np.array(trajectory[1]), np.array(trajectory[2]))
        kept.insert(0, _Kept(bundle, copied, layout, period, lin))
        del kept[_KEPT:]
    return lin


def _linearized(trajectory, layout, bundle, period) -> LTVModel:  # type: ignore[no-untyped-def]
    """The Jacobians along ``trajectory``, sample ranges shared between threads."""
    states = trajectory[0]
    n_steps, m = states.shape[0], trajectory[2].shape[1]
    n = 12 + layout[0].shape[0]
    # every entry is written by _linearize_range: no zero fill of the (N, n, n) arrays
    a = np.empty((n_steps, n, n))
    b = np.empty((n_steps, n, m))
    # the samples are independent: threads take contiguous shares
    parts = max(1, min(_threads(), n_steps // _SAMPLES_PER_THREAD))
    if parts == 1:
        _linearize_range(0, n_steps, trajectory, layout, bundle, period, a, b)
        return LTVModel(a, b)
    bounds = [i * n_steps // parts for i in range(parts + 1)]
    bundles = [bundle, *(copy.deepcopy(bundle) for _ in range(parts - 1))]
    with ThreadPoolExecutor(parts) as pool:
        done = [pool.submit(_linearize_range, bounds[i], bounds[i + 1], trajectory, layout,
                            bundles[i], period, a, b) for i in range(parts)]
        for f in done:
            f.result()
    return LTVModel(a, b)


# ---- reuse between trials and iterations
#
# Once the learning converges the trajectory barely moves from one trial (or one rehearsal
# iteration) to the next, and the Jacobians along it, with the Riccati factorization that
# depends on them and the weights alone, stay what they were. Whether they do is judged by
# the kept model itself: from its own trajectory and the feedforward change it predicts the
# new trajectory's positions (one forward sweep, O(N n²)); for a map F with F(f + δ) − F(f)
# = P δ + r, r ≈ ½ F''δδ, the model at the new point differs from the kept one along δ by
# about F''δδ = 2 r. The trust region trusts a model whose achieved reduction is at least
# ``TrustRegion.good`` = 3/4 of the predicted one, i.e. a relative misprediction of 1/4:
# so a kept model is used while 2‖r‖ ≤ ‖P δ‖ / 4 (summed over the trial), else the trajectory
# is linearized afresh. That argument holds for a smooth map; a clip or an active set that
# changed along the step is not smooth, and the kept model's misprediction is then an error
# no step from it can remove: so ‖r‖ must also be within the same fraction of the error the
# next step learns (Σ‖e‖², e = reference − position: a floor of 1/64 of it, below the 1 % a
# rehearsed step must gain to be flown). A trajectory that did not move (a converged trial,
# a repeated rehearsal) has r = 0 and Pδ = 0 and keeps the model; one moved by something
# the model cannot predict (another disturbance, noise, an unmodelled vehicle) does not.

#: ‖r‖ / ‖P δ‖ up to which a kept linearization serves a new trajectory (see above).
REUSE_TOLERANCE = 0.125
#: Linearizations kept per controller: the trial's and its rehearsal's.
_KEPT = 2


@dataclass(frozen=True)
class _Kept:
    """A linearization kept for reuse: what it was taken with and the model."""

    bundle: Any
    trajectory: tuple[np.ndarray, np.ndarray, np.ndarray]
    layout: tuple[np.ndarray, np.ndarray, bool]
    period: tuple[Any, float, float, int]
    model: LTVModel


#: per controller (weakly: a controller's linearizations go with it), most recent first
_LINEARIZED: weakref.WeakKeyDictionary[Any, list[_Kept]] = weakref.WeakKeyDictionary()


def _kept_for(controller: object) -> list[_Kept]:
    try:
        return _LINEARIZED.setdefault(controller, [])
    except TypeError:  # not weakly referable or not hashable: nothing is kept
        return []


def forget(controller: object) -> None:
    """Drop the linearizations kept for ``controller`` (the next one is taken afresh)."""
    _LINEARIZED.pop(controller, None)


def _same(x: object, y: object) -> bool:
    """Bundles (named tuples of numbers and arrays) equal by value."""
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)
                and x.shape == y.shape and bool(np.array_equal(x, y)))
    if isinstance(x, tuple) or isinstance(y, tuple):
        return (type(x) is type(y) and len(x) == len(y)  # type: ignore[arg-type]
                and all(_same(p, q) for p, q in zip(x, y, strict=True)))  # type: ignore[call-overload]
    return type(x) is type(y) and x == y


def _learned(controller: object, states: np.ndarray) -> float:
    """Σ_k ‖reference − position‖² along ``states`` (N, 12), m²: the error the next step
    learns (0 for a controller without reference tables: then nothing is reused)."""
    tables = getattr(controller, "tables", None)
    ref = getattr(tables, "position", None)
    if ref is None or ref.shape[0] < states.shape[0]:
        return 0.0
    return float(np.sum((ref[:states.shape[0]] - states[:, :3]) ** 2))


def _still_valid(kept: list[_Kept], bundle, trajectory, layout, period,  # type: ignore[no-untyped-def]
                 learned: float) -> LTVModel | None:
    """The first kept model that predicts ``trajectory`` from its own, to within
    :data:`REUSE_TOLERANCE` of both the change it predicts and ``learned`` (Σ‖e‖², m²)."""
    states, cstates, ff = trajectory
    for i, old in enumerate(kept):
        o_states, o_cstates, o_ff = old.trajectory
        if (old.bundle is not bundle or o_states.shape != states.shape
                or o_cstates.shape != cstates.shape or o_ff.shape != ff.shape
                or old.layout[2] != layout[2] or not _same(old.layout[0], layout[0])
                or not _same(old.period, period)):
            continue
        carried = layout[0]
        z0 = np.concatenate([states[0] - o_states[0], cstates[0, carried] - o_cstates[0, carried]])
        z0[3:6] = wrapped_angles(z0[3:6])
        res, pred = _misprediction(old.model.a, old.model.b, z0, ff - o_ff,
                                   np.ascontiguousarray(states[:, :3] - o_states[:, :3]))
        if math.isfinite(res) and res <= REUSE_TOLERANCE ** 2 * min(pred, learned):
            kept.insert(0, kept.pop(i))
            return old.model
    return None


def wrapped_angles(angle: np.ndarray) -> np.ndarray:
    """Angles (rad, any shape) wrapped to [−π, π): a difference of two Euler angles across
    the ±π cut is its small difference, not a turn."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True, nogil=True)
def _misprediction(a, b, z0, delta, moved):  # type: ignore[no-untyped-def]
    """(Σ_k ‖r_k‖², Σ_k ‖p_k‖²), m²: ``p`` the positions' change (N, 3) the model predicts
    from the change ``z0`` of its initial state and ``delta`` (N, F) of its feedforward,
    ``r = moved − p`` with ``moved`` (N, 3) the change seen."""
    n_steps, n = b.shape[0], b.shape[1]
    z = z0.copy()
    nxt = np.empty(n)
    res = 0.0
    pred = 0.0
    for k in range(n_steps):
        for i in range(3):
            r = moved[k, i] - z[i]
            res += r * r
            pred += z[i] * z[i]
        _step(a, b, k, z, delta, nxt)
        z, nxt = nxt, z
    return res, pred


# ---- the norm-optimal update: LQ tracking on the lifted model
#
# Augmented state ``x_k = [z_k, Δ_{k−1}]`` (m = n + F), input ``w_k = Δ_k − Δ_{k−1}``:
# ``x_{k+1} = Â_k x_k + B̂_k w_k`` with ``Â = [[A, B], [0, I]]``, ``B̂ = [B; I]``; stage cost
# ``q ‖e_k − z_k[:3]‖² + r ‖Δ_{k−1}‖² + r_rate ‖w_k‖²``. Penalizing the increments keeps the
# learned signal smooth, where a per-sample penalty alone lets it spike to reach the errors
# of the first and last samples (which the relative degree makes almost unreachable).
# The backward Riccati recursion for the quadratic term (the gains) does not depend on the
# error; only the linear term (the costate) and the forward pass do. So the gains are
# computed once per model (O(N m³)) and every error after that costs O(N m²): the
# rehearsal's iterations on a model it keeps pay only that (docs/architecture.md).


@numba.njit(cache=True, nogil=True)
def _riccati_gains(a, b, q, r, r_rate, gains, g_inv):  # type: ignore[no-untyped-def]
    """The backward Riccati recursion of the augmented problem (comment above): the
    feedback gains ``K_k`` (N, F, m) and ``G_k⁻¹ = (r_rate I + B̂ᵀ S_{k+1} B̂)⁻¹`` (N, F, F).

    On the blocks of ``Â = [[A, B], [0, I]]`` and ``B̂ = [B; I]``: two matrix products per
    sample, into work arrays (no allocation). ``SÂ = S[:, :n] [A | B]`` plus ``S[:, n:]``
    on its last F columns, whose last F columns are ``S B̂``; ``P = ÂᵀSÂ = [A | B]ᵀ
    (SÂ)[:n] + (SÂ)[n:]`` on its last F rows, whose last F columns are ``M = ÂᵀSB̂``. Then
    ``G = r_rate I + B̂ᵀSB̂``, ``K = G⁻¹Mᵀ`` and ``S ← P − MK``, symmetrized. (The two
    products by BLAS: at 33 × 30 × 33 it ran twice as fast as the same loops compiled here,
    measured; the rest is O(m² F).)"""
    n_steps, n, mi = a.shape[0], a.shape[1], b.shape[2]
    m = n + mi
    s = np.zeros((m, m))
    for i in range(3):
        s[i, i] = q
    for i in range(mi):
        s[n + i, n + i] = r
    ab = np.empty((n, m))  # [A_k | B_k], the rows of Â above its identity
    sa = np.empty((m, m))
    p = np.empty((m, m))
    gm = np.empty((mi, mi))
    gi = np.empty((mi, mi))
    for k in range(n_steps - 1, -1, -1):
        ak, bk = a[k], b[k]
        for i in range(n):
            for j in range(n):
                ab[i, j] = ak[i, j]
            for j in range(mi):
                ab[i, n + j] = bk[i, j]
        np.dot(s[:n].T, ab, sa)  # S[:, :n] [A | B] (S is symmetric)
        for i in range(m):
            for j in range(mi):
                sa[i, n + j] += s[i, n + j]
        np.dot(ab.T, sa[:n], p)
        for i in range(mi):
            for j in range(m):
                p[n + i, j] += sa[n + i, j]
        for i in range(mi):
            for j in range(mi):
                v = sa[n + i, n + j]
                for t in range(n):
                    v += bk[t, i] * sa[t, n + j]
                gm[i, j] = v
        for i in range(mi):  # G symmetric to the bit
            gm[i, i] += r_rate
            for j in range(i):
                gm[i, j] = gm[j, i] = 0.5 * (gm[i, j] + gm[j, i])
        _spd_inverse(gm, gi)
        kk = gains[k]
        for i in range(mi):
            for j in range(m):
                v = 0.0
                for t in range(mi):
                    v += gi[i, t] * p[j, n + t]
                kk[i, j] = v
            for t in range(mi):
                g_inv[k, i, t] = gi[i, t]
        # S ← P − M G⁻¹ Mᵀ on the upper triangle, mirrored: exactly symmetric
        for i in range(m):
            for j in range(i, m):
                v = p[i, j]
                for t in range(mi):
                    v -= p[i, n + t] * kk[t, j]
                s[i, j] = v
            for j in range(i):
                s[i, j] = s[j, i]
        if k > 0:
            for i in range(3):
                s[i, i] += q
            for i in range(mi):
                s[n + i, n + i] += r


@numba.njit(cache=True, nogil=True)
def _spd_inverse(g, out):  # type: ignore[no-untyped-def]
    """The inverse of a small symmetric positive definite ``g`` (F, F) into ``out``, by its
    Cholesky factor (no allocation)."""
    f = g.shape[0]
    lo = out  # the factor L in the lower triangle first, then the inverse over it
    for i in range(f):
        for j in range(i + 1):
            v = g[i, j]
            for p in range(j):
                v -= lo[i, p] * lo[j, p]
            lo[i, j] = math.sqrt(v) if i == j else v / lo[j, j]
    # L⁻¹ in place (lower), then G⁻¹ = L⁻ᵀ L⁻¹
    for i in range(f):
        lo[i, i] = 1.0 / lo[i, i]
        for j in range(i):
            v = 0.0
            for p in range(j, i):
                v -= lo[i, p] * lo[p, j]
            lo[i, j] = v * lo[i, i]
    for i in range(f):
        for j in range(i + 1):
            v = 0.0
            for p in range(i, f):
                v += lo[p, i] * lo[p, j]
            out[j, i] = v
    for i in range(f):
        for j in range(i):
            out[i, j] = out[j, i]


@numba.njit(cache=True, nogil=True)
def _riccati_solve(a, b, gains, g_inv, err, q):  # type: ignore[no-untyped-def]
    """The optimal feedforward change (N, F) for ``err`` (N + 1, 3) given the gains of
    :func:`_riccati_gains`: the costate backward (``s_k = (Â − B̂K)ᵀ s_{k+1} + q e_k``, the
    offsets ``G⁻¹ B̂ᵀ s_{k+1}``), then the closed loop forward. O(N m²)."""
    n_steps, n, mi = a.shape[0], a.shape[1], b.shape[2]
    m = n + mi
    s = np.zeros(m)
    s_new = np.empty(m)
    bs = np.empty(mi)
    offsets = np.empty((n_steps, mi))
    for i in range(3):
        s[i] = q * err[n_steps, i]
    for k in range(n_steps - 1, -1, -1):
        ak, bk, kk = a[k], b[k], gains[k]
        for i in range(mi):
            v = s[n + i]
            for p in range(n):
                v += bk[p, i] * s[p]
            bs[i] = v
        for i in range(mi):
            v = 0.0
            for j in range(mi):
                v += g_inv[k, i, j] * bs[j]
            offsets[k, i] = v
        for col in range(n):
            s_new[col] = 0.0
        for p in range(n):
            c = s[p]
            if c != 0.0:
                for col in range(n):
                    s_new[col] += c * ak[p, col]
        for i in range(mi):
            s_new[n + i] = bs[i]
        for i in range(mi):
            c = bs[i]
            for col in range(m):
                s_new[col] -= c * kk[i, col]
        for col in range(m):
            s[col] = s_new[col]
        if k > 0:
            for i in range(3):
                s[i] += q * err[k, i]
    z = np.zeros(m)
    z_new = np.empty(m)
    w = np.empty(mi)
    delta = np.empty((n_steps, mi))
    for k in range(n_steps):
        ak, bk, kk = a[k], b[k], gains[k]
        for i in range(mi):
            v = offsets[k, i]
            for col in range(m):
                v -= kk[i, col] * z[col]
            w[i] = v
        for i in range(n):
            v = 0.0
            for col in range(n):
                v += ak[i, col] * z[col]
            for j in range(mi):
                v += bk[i, j] * (z[n + j] + w[j])
            z_new[i] = v
        for j in range(mi):
            z_new[n + j] = z[n + j] + w[j]
        for col in range(m):
            z[col] = z_new[col]
        for j in range(mi):
            delta[k, j] = z[n + j]
    return delta


@dataclass(frozen=True)
class NormOptimalSolver:
    """The norm-optimal update on one lifted model, factored once for any error.

    Minimizes ``Σ_k ‖e_k − Δy_k‖² + regularization ‖Δf_k‖² + smoothness ‖Δf_k − Δf_{k−1}‖²``
    on ``model`` (Δy = P Δf). :meth:`factor` runs the error-independent backward Riccati
    recursion (O(N m³), m = n + F); :meth:`step` then costs O(N m²) per error, so a caller
    that keeps the model (the rehearsal's Gauss-Newton iterations) re-solves for a new
    error at a small fraction of a fresh update.

    Attributes:
        model: the lifted model.
        regularization, smoothness: the weights above (per m² of error).
        gains: ``K_k`` (N, F, m); ``g_inv``: ``G_k⁻¹`` (N, F, F).
    """

    model: LTVModel
    regularization: float
    smoothness: float
    gains: np.ndarray
    g_inv: np.ndarray

    @classmethod
    def factor(cls, model: LTVModel, regularization: float = 1e-6,
               smoothness: float = 1e-2) -> NormOptimalSolver:
        reg = positive("regularization", regularization)
        smooth = positive("smoothness", smoothness)
        done = model.factored.get((reg, smooth))
        if done is not None:  # a model kept between trials brings its factorization
            return cls(model, reg, smooth, *done)
        n_steps, n, mi = model.b.shape
        gains = np.empty((n_steps, mi, n + mi))
        g_inv = np.empty((n_steps, mi, mi))
        _riccati_gains(model.a, model.b, 1.0, reg, smooth, gains, g_inv)
        model.factored[(reg, smooth)] = (gains, g_inv)
        return cls(model, reg, smooth, gains, g_inv)

    def step(self, error: np.ndarray) -> np.ndarray:
        """The change of the feedforward (N, F) for ``error`` (N + 1, 3) m, the trial's
        reference − measured position at instants 0..N."""
        _check_error(self.model, error)
        return _riccati_solve(self.model.a, self.model.b, self.gains, self.g_inv,
                              np.ascontiguousarray(error, dtype=float), 1.0)


def _check_error(model: LTVModel, error: np.ndarray) -> None:
    if error.shape != (model.steps + 1, 3):
        raise ValueError(f"error: expected shape {(model.steps + 1, 3)}, got {error.shape}")


def norm_optimal_step(model: LTVModel, error: np.ndarray, regularization: float = 1e-6,
                      smoothness: float = 1e-2) -> np.ndarray:
    """The norm-optimal change of the feedforward, (N, F), for ``error`` (N + 1, 3) m.

    Minimizes ``Σ_k ‖e_k − Δy_k‖² + regularization ‖Δf_k‖² + smoothness ‖Δf_k − Δf_{k−1}‖²``
    on ``model`` (Δy = P Δf); ``error`` is the last trial's reference − measured position at
    instants 0..N. One :meth:`NormOptimalSolver.factor` and one step.
    """
    _check_error(model, error)
    return NormOptimalSolver.factor(model, regularization, smoothness).step(error)
