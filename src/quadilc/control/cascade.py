"""Hierarchical feedback: a position loop, the exact inversion, an attitude loop, allocation.

Position loop (x, y, z) → commanded thrust acceleration ``a`` (m/s², world frame) → thrust
``u1 = m ‖a + g e_z‖`` and desired roll/pitch from the exact inversion of the force equations
at the reference yaw → attitude loop (φ, θ, ψ) → angular accelerations → moments with the
gyroscopic terms compensated → priority allocation into the rotor limits.

Each loop runs one of three per-axis laws (MPC, PID, sliding mode) at its own period, a
multiple of the control period; everything is one compiled step, so a full control step costs
microseconds. The controller state (estimates, integrators, held moves) is a flat array that
is passed in and returned, which is what lets the learning layer linearize the closed loop.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from quadilc.control.mpc import predict_one_step, solve_axis_mpc, update_disturbance_estimate
from quadilc.control.qp import QP_SOLVED
from quadilc.plant.mixer import allocate_with_priority

LAW_MPC, LAW_PID, LAW_SMC = 0, 1, 2
FLAG_QP_FAILED, FLAG_SATURATED, FLAG_BAD_MEASUREMENT = 1, 2, 4

# controller state layout
CS_STARTED = 0
CS_POS = 1  # 3 axes x [dhat or integral, predicted position, predicted rate, held move]
CS_ATT = 13  # 3 axes x [dhat or integral, predicted angle, predicted rate, held move]
CS_LAST = 25  # last finite measurement (12)
CS_SATURATED = 37  # 1 when the last command had to be cut to the rotor limits
CONTROLLER_STATE_SIZE = 38

# model array layout
M_MASS, M_G, M_IX, M_IY, M_IZ, M_ARM, M_KYAW, M_FMIN, M_FMAX, M_TILT, M_DT = range(11)


@numba.njit(cache=True, inline="always")
def _wrap(a):  # type: ignore[no-untyped-def]
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, inline="always")
def _sat(x):  # type: ignore[no-untyped-def]
    return min(1.0, max(-1.0, x))


@numba.njit(cache=True, inline="always")
def _bounded(dhat, lim):  # type: ignore[no-untyped-def]
    # anti-windup: a disturbance estimate beyond the command range cannot be compensated,
    # and when the rotors saturate unseen (a fault) the estimate would otherwise run away
    span = 0.5 * max(abs(lim[0]), abs(lim[1]))
    return min(span, max(-span, dhat))


@numba.njit(cache=True)
def _axis_law(kind, gains, cs, base, dt, err, err_rate):  # type: ignore[no-untyped-def]
    """PID or sliding-mode feedback acceleration for one axis (e = reference − measured).

    The PID integral is kept in ``cs[base]``.
    """
    if kind == LAW_PID:
        integ = cs[base] + err * dt
        lim = gains[3]
        integ = min(lim, max(-lim, integ))
        cs[base] = integ
        return gains[0] * err + gains[1] * integ + gains[2] * err_rate
    # sliding surface s = ė + λ e; u = u_eq + K sat(s/Φ) + k_s s
    lam = gains[4]
    s = err_rate + lam * err
    return lam * err_rate + gains[5] * _sat(s / gains[6]) + gains[7] * s


@numba.njit(cache=True)
def cascade_step(k, meas, cs, ff, ref_p, ref_v, ref_a, ref_att, kinds, model, pos_lim,
                 att_lim, gains, pos_mpc, att_mpc, u_out):  # type: ignore[no-untyped-def]
    """One control period. Writes the input into ``u_out`` (4,), updates ``cs`` in place.

    ``k`` is the control-step index into the reference tables: ``ref_p``, ``ref_v``,
    ``ref_a`` (K, 3) position, velocity, acceleration and ``ref_att`` (K, 9) the nominal
    attitude of the reference from the exact inversion, [φ θ ψ, φ̇ θ̇ ψ̇, φ̈ θ̈ ψ̈].
    ``ff`` (3,) is a feedforward acceleration (m/s²) added to the position loop's command
    (the learning controllers' input). ``kinds`` = [position law, attitude law, position
    period, attitude period, position MPC prediction step, attitude MPC prediction step],
    the last four in control periods. Returns a bit set of FLAG_* values.
    """
    flags = 0
    x = cs[CS_LAST:CS_LAST + 12]
    finite = True
    for i in range(12):
        if not math.isfinite(meas[i]):
            finite = False
    if finite:
        for i in range(12):
            x[i] = meas[i]
    else:
        flags |= FLAG_BAD_MEASUREMENT
        if cs[CS_STARTED] == 0.0:
            # nothing seen yet: hold a level hover
            u_out[0] = model[M_MASS] * model[M_G]
            u_out[1] = 0.0
            u_out[2] = 0.0
            u_out[3] = 0.0
            return flags
    pos_kind, att_kind, n_pos, n_att = kinds[0], kinds[1], kinds[2], kinds[3]
    h_pos, h_att = kinds[4], kinds[5]
    mass, g = model[M_MASS], model[M_G]
    started = cs[CS_STARTED] != 0.0
    # conditional integration (anti-windup): after a command cut to the rotor limits, what
    # the vehicle did says nothing about the disturbance, so the estimates hold
    correct = started and cs[CS_SATURATED] == 0.0

    # ---- position loop -> thrust acceleration (world frame)
    a_cmd = np.empty(3)
    for ax in range(3):
        base = CS_POS + 4 * ax
        err = x[ax] - ref_p[k, ax]
        err_rate = x[6 + ax] - ref_v[k, ax]
        if pos_kind == LAW_MPC:
            if correct:
                cs[base] = _bounded(update_disturbance_estimate(
                    pos_mpc, cs[base], cs[base + 1], cs[base + 2], x[ax], x[6 + ax]),
                    pos_lim[ax])
            if k % n_pos == 0:
                fa = pos_mpc.ff_acc
                for i in range(fa.shape[0]):
                    fa[i] = ref_a[k + i * h_pos, ax]
                move, status = solve_axis_mpc(pos_mpc, err, err_rate, fa, cs[base],
                                              pos_lim[ax, 0], pos_lim[ax, 1])
                if status != QP_SOLVED:
                    flags |= FLAG_QP_FAILED
                cs[base + 3] = move
            a = ref_a[k, ax] - cs[base] + cs[base + 3] + ff[ax]
        else:
            if k % n_pos == 0:
                cs[base + 3] = _axis_law(pos_kind, gains[0], cs, base, n_pos * model[M_DT],
                                         -err, -err_rate)
            a = ref_a[k, ax] + cs[base + 3] + ff[ax]
        a_cmd[ax] = min(pos_lim[ax, 1], max(pos_lim[ax, 0], a))

    # ---- exact inversion of the force equations at the reference yaw
    psi_d = ref_att[k, 2]
    fx, fy, fz = mass * a_cmd[0], mass * a_cmd[1], mass * (a_cmd[2] + g)
    thrust = math.sqrt(fx * fx + fy * fy + fz * fz)
    if fz < 0.0 and model[M_FMIN] < 0.0:
        # rotors that can push (the paper-literal model): keep the vehicle upright and
        # reverse the thrust instead of flipping over
        thrust = -thrust
    nx, ny, nz = fx / thrust, fy / thrust, fz / thrust
    sp, cp = math.sin(psi_d), math.cos(psi_d)
    tilt = model[M_TILT]
    angle_cmd = np.empty(3)
    angle_cmd[0] = min(tilt, max(-tilt, math.asin(min(1.0, max(-1.0, nx * sp - ny * cp)))))
    angle_cmd[1] = min(tilt, max(-tilt, math.atan2(nx * cp + ny * sp, nz)))
    angle_cmd[2] = psi_d

    # ---- attitude loop -> angular accelerations; the reference's own attitude motion is
    # feedforward, the commanded angles (which carry the position feedback) the set point
    alpha = np.empty(3)
    for ax in range(3):
        base = CS_ATT + 4 * ax
        ang, rate = x[3 + ax], x[9 + ax]
        err = _wrap(ang - angle_cmd[ax])
        err_rate = rate - ref_att[k, 3 + ax]
        acc_ff = ref_att[k, 6 + ax]
        if att_kind == LAW_MPC:
            if correct:
                cs[base] = _bounded(update_disturbance_estimate(
                    att_mpc, cs[base], cs[base + 1], cs[base + 2], ang, rate), att_lim[ax])
            if k % n_att == 0:
                fa = att_mpc.ff_acc
                for i in range(fa.shape[0]):
                    fa[i] = ref_att[k + i * h_att, 6 + ax]
                move, status = solve_axis_mpc(att_mpc, err, err_rate, fa, cs[base],
                                              att_lim[ax, 0], att_lim[ax, 1])
                if status != QP_SOLVED:
                    flags |= FLAG_QP_FAILED
                cs[base + 3] = move
            alpha[ax] = acc_ff - cs[base] + cs[base + 3]
        else:
            if k % n_att == 0:
                cs[base + 3] = _axis_law(att_kind, gains[1], cs, base, n_att * model[M_DT],
                                         -err, -err_rate)
            alpha[ax] = acc_ff + cs[base + 3]
        alpha[ax] = min(att_lim[ax, 1], max(att_lim[ax, 0], alpha[ax]))

    # ---- moments with the gyroscopic terms compensated, then priority allocation
    ix, iy, iz, arm = model[M_IX], model[M_IY], model[M_IZ], model[M_ARM]
    p_r, q_r, r_r = x[9], x[10], x[11]
    u = np.empty(4)
    u[0] = thrust
    u[1] = (ix * alpha[0] - (iy - iz) * q_r * r_r) / arm
    u[2] = (iy * alpha[1] - (iz - ix) * p_r * r_r) / arm
    u[3] = iz * alpha[2] - (ix - iy) * q_r * p_r
    if not allocate_with_priority(u, model[M_KYAW], model[M_FMIN], model[M_FMAX], u_out):
        flags |= FLAG_SATURATED

    # ---- one-step predictions for the next correction, with what was actually commanded
    if pos_kind == LAW_MPC:
        scale = u_out[0] / thrust
        for ax in range(3):
            base = CS_POS + 4 * ax
            a_applied = scale * a_cmd[ax] + ((scale - 1.0) * g if ax == 2 else 0.0)
            cs[base + 1], cs[base + 2] = predict_one_step(pos_mpc, x[ax], x[6 + ax],
                                                          a_applied + cs[base])
    if att_kind == LAW_MPC:
        applied = np.empty(3)
        applied[0] = (u_out[1] * arm + (iy - iz) * q_r * r_r) / ix
        applied[1] = (u_out[2] * arm + (iz - ix) * p_r * r_r) / iy
        applied[2] = (u_out[3] + (ix - iy) * q_r * p_r) / iz
        for ax in range(3):
            base = CS_ATT + 4 * ax
            cs[base + 1], cs[base + 2] = predict_one_step(att_mpc, x[3 + ax], x[9 + ax],
                                                          applied[ax] + cs[base])
    cs[CS_STARTED] = 1.0
    cs[CS_SATURATED] = 1.0 if flags & FLAG_SATURATED else 0.0
    return flags
