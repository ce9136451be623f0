"""Hierarchical feedback, compiled: position loop, exact inversion, attitude loop, allocation.

Position loop (x, y, z) → commanded thrust acceleration ``a`` (m/s², world frame) → thrust
``u1 = m ‖a + g e_z‖`` and desired roll/pitch from the exact inversion of the force equations
at the measured yaw (or the reference's) → attitude loop (φ, θ, ψ) → angular accelerations →
moments with the gyroscopic terms compensated → priority allocation into the rotor limits.

Each loop runs a per-axis law (:mod:`quadilc.control.loop_laws`: MPC, PID, sliding mode, or
any law registered there) at its own period, a multiple of the control period; everything is
one compiled step, so a full control step costs microseconds. The controller state
(estimates, integrators, held moves) is a flat array that is passed in and returned, which
is what lets the learning layer linearize the closed loop (docs/architecture.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc.control.base import (
    FLAG_BAD_MEASUREMENT,
    FLAG_SATURATED,
    controller_step,
)
from quadilc.control.loop_laws import (
    AXIS_SLOTS,
    CARRIED_SLOTS,
    law_command,
    law_estimate,
    law_predict,
)
from quadilc.control.tables import ReferenceTables
from quadilc.plant.mixer import allocate_with_priority
from quadilc.plant.rotations import body_rates, rotation_zyx

#: What the cascade emits: the paper's input, thrust + body-rate setpoints, or thrust +
#: attitude setpoints (for an autopilot's inner loop, :mod:`quadilc.sim.autopilot`).
OUTPUT_MOMENTS, OUTPUT_RATES, OUTPUT_ATTITUDE = 0, 1, 2
OUTPUTS = {"moments": OUTPUT_MOMENTS, "rates": OUTPUT_RATES, "attitude": OUTPUT_ATTITUDE}

# controller state layout
CS_STARTED = 0
CS_POS = 1  # 3 axes x AXIS_SLOTS (loop_laws)
CS_ATT = CS_POS + 3 * AXIS_SLOTS
CS_LAST = CS_ATT + 3 * AXIS_SLOTS  # last finite measurement (12)
CONTROLLER_STATE_SIZE = CS_LAST + 12

#: The controller-state entries that carry over from one step to the next (estimates and
#: one-step predictions; held moves are recomputed before use when a loop runs every period).
CARRIED_STATE = np.array([base + AXIS_SLOTS * a + i for base in (CS_POS, CS_ATT)
                          for a in range(3) for i in CARRIED_SLOTS], dtype=np.int64)

# Layout of the bundle's scratch array (``CascadeData.work``): the step's small vectors live
# there instead of being allocated, so the step and its helpers are compiled without
# reference counting (with it, every call paid an atomic increment and decrement for each of
# the bundle's ~60 arrays: about half of a control step; docs/architecture.md).
W_ACC, W_ANGLE, W_ALPHA, W_INPUT, W_APPLIED, W_DRAG = 0, 3, 6, 9, 13, 16  # 3, 3, 3, 4, 3, 3
W_ROTATION, W_LIMITS, W_RATES, W_BODY, W_MEASURED = 19, 28, 34, 37, 40  # 9, 6, 3, 3, 3
#: Length of ``CascadeData.work``.
CASCADE_WORK = 43


class CascadeData(NamedTuple):
    """The cascade's kernel bundle: both loops' laws, the model, limits and reference.

    Attributes:
        position, attitude: the loops' law bundles (:mod:`quadilc.control.loop_laws`).
        mass .. max_rotor_thrust: the controller's model of the vehicle (SI units,
            :class:`~quadilc.plant.params.QuadrotorParams`).
        max_tilt: bound on the desired roll and pitch, rad.
        position_limits: (3, 2) bounds on the thrust acceleration, m/s².
        attitude_limits: (3, 2) bounds on the angular acceleration, rad/s².
        tables: the reference on the control grid.
        output: OUTPUT_MOMENTS, OUTPUT_RATES or OUTPUT_ATTITUDE.
        rate_gain: the proportional attitude gain that makes body-rate setpoints, 1/s.
        max_rate: bound on the body-rate setpoints, rad/s.
        tilt_guard_cot: cot of the tilt guard: the commanded force's vertical part is held
            at ≥ this × its horizontal part (:func:`guarded_vertical_force`).
        brake_angle: |φ|, |θ| the attitude loop brakes short of, rad (:func:`braking_guard`).
        brake_gains: (ω², τ) of the braking guard: 1/s², s (the attitude loop's bandwidth).
        dynamic_authority: (roll/pitch, yaw) fractions of the authority the rotors have at
            the commanded thrust that the attitude loop may use (:func:`attitude_limits_at`);
            (0, 0): the fixed limits at hover (``attitude_limits``).
        moment_feedforward: the feedforward has 6 channels; the last three (rad/s², roll,
            pitch, yaw) are added to the attitude loop's command after its limits, so a
            learner reaches the moments where the attitude loop's authority is what limits.
        invert_at_measured_yaw: invert the thrust direction at the measured yaw (else the
            reference's).
        yaw_rate_budget: bound on |yaw-rate setpoint − measured body yaw rate|, rad/s
            (rates output; inf: none).
        attitude_lead: lead time of the attitude setpoints, s (attitude output).
        tilt_rate_budget: a time, s: |roll- or pitch-rate setpoint − measured body rate| is
            kept within that axis's angular-acceleration limit (``attitude_limits``) times
            it (rates output; inf: none).
        drag: (3,) the model's body-frame linear drag per unit mass, ``diag(d_x, d_y, d_z)``
            in 1/s (Faessler, Franchi & Scaramuzza 2018: ``a_drag = −R D Rᵀ v``), at hover
            thrust; zeros for no drag model (:func:`drag_compensation`).
        work: (CASCADE_WORK,) scratch for the step's small vectors (layout W_*), overwritten
            by every step: like the QPs' workspaces, one bundle must not step in two threads
            at once (each batch job and linearization thread has its own).
    """

    position: object
    attitude: object
    mass: float
    gravity: float
    Ix: float
    Iy: float
    Iz: float
    arm_length: float
    yaw_moment_coefficient: float
    min_rotor_thrust: float
    max_rotor_thrust: float
    max_tilt: float
    position_limits: np.ndarray
    attitude_limits: np.ndarray
    tables: ReferenceTables
    output: int
    rate_gain: float
    max_rate: float
    tilt_guard_cot: float
    brake_angle: float
    brake_gains: tuple[float, float]
    moment_feedforward: bool
    dynamic_authority: tuple[float, float]
    drag: np.ndarray
    invert_at_measured_yaw: bool
    yaw_rate_budget: float
    attitude_lead: float
    tilt_rate_budget: float
    work: np.ndarray


@numba.njit(cache=True, inline="always")
def _wrap(a):  # type: ignore[no-untyped-def]
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@implements(controller_step, CascadeData, nrt=False)
def cascade_step(c, k, meas, cs, ff, u_out):  # type: ignore[no-untyped-def]
    """One control period of the cascade (see :func:`quadilc.control.base.controller_step`).

    ``ff`` (3,) is a feedforward acceleration (m/s², world frame) added to the position
    loop's command (the learning controllers' input); with ``c.moment_feedforward`` it is
    (6,), its last three an angular acceleration (rad/s²) added to the attitude loop's
    command after that loop's limits (the allocation still keeps the rotors in range).
    Allocates nothing (its vectors are slices of ``c.work``).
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
            u_out[0] = c.mass * c.gravity
            u_out[1] = 0.0
            u_out[2] = 0.0
            u_out[3] = 0.0
            return flags
    tb = c.tables
    mass, g = c.mass, c.gravity
    started = cs[CS_STARTED] != 0.0
    # the estimates correct also after a command cut to the rotor limits: the one-step
    # predictions are made with what the allocation applied (the thrust after its clip, the
    # moments after its priority), so the prediction error is still the disturbance's. A
    # hold after any cut (the former anti-windup) made the step jump with the feedforward
    # where the cut starts (docs/paper-scenario.md); the estimates' bound to the command
    # range (the laws') is the anti-windup left
    correct = started
    pos_lim, att_lim = c.position_limits, c.attitude_limits
    # each read of a nested bundle costs a reference-count update per array inside it
    pos_law, att_law = c.position, c.attitude
    w = c.work

    # ---- position loop -> thrust acceleration (world frame)
    a_cmd = w[W_ACC:W_ACC + 3]
    for ax in range(3):
        base = CS_POS + AXIS_SLOTS * ax
        err = x[ax] - tb.position[k, ax]
        err_rate = x[6 + ax] - tb.velocity[k, ax]
        if correct:
            law_estimate(pos_law, cs, base, x[ax], x[6 + ax], pos_lim[ax])
        a, law_flags = law_command(pos_law, cs, base, k, err, err_rate, tb.acceleration, ax,
                                   pos_lim[ax])
        flags |= law_flags
        a_cmd[ax] = a + ff[ax]
    drag = w[W_DRAG:W_DRAG + 3]
    drag_compensation(c, k, x, a_cmd, drag)
    for ax in range(3):
        a_cmd[ax] = min(pos_lim[ax, 1], max(pos_lim[ax, 0], a_cmd[ax]))

    # ---- exact inversion of the force equations at the reference yaw, or at the heading
    # the vehicle has (then a yaw error rotates no thrust away from where it is wanted)
    psi_d = tb.attitude[k, 2]
    psi_inv = _inversion_yaw(c, psi_d, x[5])
    fx, fy, fz = mass * a_cmd[0], mass * a_cmd[1], mass * (a_cmd[2] + g)
    # the tilt guard: the body z axis stays short of horizontal, whatever the actuators
    fz_guarded = guarded_vertical_force(fz, math.sqrt(fx * fx + fy * fy), c.tilt_guard_cot,
                                        mass * g)
    if fz_guarded != fz:
        fz = fz_guarded
        a_cmd[2] = fz / mass - g  # what is commanded, for the one-step predictions
    thrust = math.sqrt(fx * fx + fy * fy + fz * fz)
    nx, ny, nz = fx / thrust, fy / thrust, fz / thrust
    sp, cp = math.sin(psi_inv), math.cos(psi_inv)
    tilt = c.max_tilt
    angle_cmd = w[W_ANGLE:W_ANGLE + 3]
    angle_cmd[0] = min(tilt, max(-tilt, math.asin(min(1.0, max(-1.0, nx * sp - ny * cp)))))
    angle_cmd[1] = min(tilt, max(-tilt, math.atan2(nx * cp + ny * sp, nz)))
    angle_cmd[2] = psi_d
    if c.output != OUTPUT_MOMENTS:
        _setpoints(c, k, x, angle_cmd, thrust, u_out)
        _predict_position(pos_law, g, cs, x, a_cmd, u_out[0] / thrust, drag)
        cs[CS_STARTED] = 1.0
        return flags

    # ---- attitude loop -> angular accelerations; the reference's own attitude motion is
    # feedforward, the commanded angles (which carry the position feedback) the set point
    cmd_lim = att_lim
    if c.dynamic_authority[0] > 0.0:
        cmd_lim = w[W_LIMITS:W_LIMITS + 6].reshape((3, 2))
        _attitude_limits_into(c, thrust, cmd_lim)
    alpha = w[W_ALPHA:W_ALPHA + 3]
    for ax in range(3):
        base = CS_ATT + AXIS_SLOTS * ax
        ang, rate = x[3 + ax], x[9 + ax]
        err = _wrap(ang - angle_cmd[ax])
        err_rate = rate - tb.attitude[k, 3 + ax]
        if correct:
            law_estimate(att_law, cs, base, ang, rate, att_lim[ax])
        al, law_flags = law_command(att_law, cs, base, k, err, err_rate, tb.attitude,
                                    6 + ax, cmd_lim[ax])
        flags |= law_flags
        if ax < 2:
            al = braking_guard(al, ang, rate, c.brake_angle, c.brake_gains)
        alpha[ax] = min(cmd_lim[ax, 1], max(cmd_lim[ax, 0], al))
        if c.moment_feedforward:
            alpha[ax] += ff[3 + ax]

    # ---- moments with the gyroscopic terms compensated, then priority allocation
    ix, iy, iz, arm = c.Ix, c.Iy, c.Iz, c.arm_length
    p_r, q_r, r_r = x[9], x[10], x[11]
    u = w[W_INPUT:W_INPUT + 4]
    u[0] = thrust
    u[1] = (ix * alpha[0] - (iy - iz) * q_r * r_r) / arm
    u[2] = (iy * alpha[1] - (iz - ix) * p_r * r_r) / arm
    u[3] = iz * alpha[2] - (ix - iy) * q_r * p_r
    if not allocate_with_priority(u, c.yaw_moment_coefficient, c.min_rotor_thrust,
                                  c.max_rotor_thrust, u_out):
        flags |= FLAG_SATURATED

    # ---- one-step predictions for the next correction, with what was actually commanded
    _predict_position(pos_law, g, cs, x, a_cmd, u_out[0] / thrust, drag)
    applied = w[W_APPLIED:W_APPLIED + 3]
    applied[0] = (u_out[1] * arm + (iy - iz) * q_r * r_r) / ix
    applied[1] = (u_out[2] * arm + (iz - ix) * p_r * r_r) / iy
    applied[2] = (u_out[3] + (ix - iy) * q_r * p_r) / iz
    for ax in range(3):
        law_predict(att_law, cs, CS_ATT + AXIS_SLOTS * ax, x[3 + ax], x[9 + ax],
                    applied[ax])
    cs[CS_STARTED] = 1.0
    return flags


@numba.njit(cache=True)
def attitude_limits_at(c, thrust):  # type: ignore[no-untyped-def]
    """Bounds (3, 2) on the angular acceleration (rad/s²) at the commanded ``thrust`` (N).

    The rotors' moment authority depends on the thrust they already carry: each rotor can
    move ``min(F_max − T/4, T/4 − F_min)`` (N) either way, so roll/pitch get
    ``2 l · margin / I`` and yaw ``4 k · margin / I_z``, times ``c.dynamic_authority``'s
    fractions (the rest is the allocation's margin). At the hover thrust these are the fixed
    ``attitude_limits``; above it a vehicle fighting a downward push has more. They are never
    narrower than the fixed limits: where the margin is smaller (a thrust below hover, or
    near the ceiling) the allocation's priority keeps the rotors in range, as it does for
    the fixed limits; narrowing there cost the attitude loop the authority a learned thrust
    cut takes away (docs/paper-scenario.md).
    """
    out = np.empty((3, 2))
    _attitude_limits_into(c, thrust, out)
    return out


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _attitude_limits_into(c, thrust, out):  # type: ignore[no-untyped-def]
    """:func:`attitude_limits_at` into ``out`` (3, 2), allocating nothing."""
    t = min(4.0 * c.max_rotor_thrust, max(4.0 * c.min_rotor_thrust, thrust))
    margin = max(0.0, min(c.max_rotor_thrust - 0.25 * t, 0.25 * t - c.min_rotor_thrust))
    roll = c.dynamic_authority[0] * 2.0 * margin * c.arm_length
    yaw = c.dynamic_authority[1] * 4.0 * margin * c.yaw_moment_coefficient / c.Iz
    out[0, 0], out[0, 1] = -roll / c.Ix, roll / c.Ix
    out[1, 0], out[1, 1] = -roll / c.Iy, roll / c.Iy
    out[2, 0], out[2, 1] = -yaw, yaw
    # at least the hover authority (the fixed limits)
    for ax in range(3):
        out[ax, 0] = min(out[ax, 0], c.attitude_limits[ax, 0])
        out[ax, 1] = max(out[ax, 1], c.attitude_limits[ax, 1])


@numba.njit(cache=True, inline="always")
def braking_guard(alpha, ang, rate, limit, gains):  # type: ignore[no-untyped-def]
    """The angular acceleration ``alpha`` (rad/s²) with the braking guard of a roll/pitch axis.

    The angle predicted one loop time constant ahead, ``ang + τ rate``, must stay within
    ``±limit`` (rad): its excess is fed back at the loop's own stiffness ω², on top of
    whatever the law commands (its disturbance compensation stays). An attitude command
    swinging fast near the tilt guard (the body axis sweeps ~100° in 60 ms at the paper's
    disturbance minima) is then followed without overshooting past π/2. Returns ``alpha``
    itself when the prediction is inside the limit.
    """
    w2, tau = gains
    pred = ang + tau * rate
    if pred > limit:
        return alpha - w2 * (pred - limit)
    if pred < -limit:
        return alpha - w2 * (pred + limit)
    return alpha


@numba.njit(cache=True, inline="always")
def guarded_vertical_force(fz, fh, cot_guard, weight):  # type: ignore[no-untyped-def]
    """The commanded vertical force (N) with the tilt guard: at least ``fh · cot_guard``.

    ``fh`` is the horizontal part of the commanded force, N. A hard clip at the guard jumps
    the attitude command at each crossing (an attitude loop fast enough to follow it swings
    past the guard and beyond π/2); this holds ``fz`` by a smooth maximum: unchanged above
    ``c + b`` (``c = fh cot_guard + 10⁻³ weight``, ``b = c / 2``), ``c`` below ``c − b``,
    and a quadratic blend in between, continuous with its slope. The small floor keeps the
    thrust direction defined when the commanded force has no horizontal part. Returns fz
    itself (the same bits) wherever the guard is inactive.
    """
    c = fh * cot_guard + 1e-3 * weight
    b = 0.5 * c
    if fz >= c + b:
        return fz
    if fz <= c - b:
        return c
    d = fz - c + b
    return c + d * d / (4.0 * b)


@numba.njit(cache=True, inline="always")
def _inversion_yaw(c, psi_ref, psi_meas):  # type: ignore[no-untyped-def]
    """The yaw at which the thrust direction is inverted into roll and pitch: the measured
    yaw (``c.invert_at_measured_yaw``), else the reference's."""
    return psi_meas if c.invert_at_measured_yaw else psi_ref


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def drag_compensation(c, k, x, a_cmd, out):  # type: ignore[no-untyped-def]
    """Add to the thrust acceleration ``a_cmd`` (3,) (m/s², world) what the model's drag
    takes away, ``R D Rᵀ v`` at the measured attitude ``R`` and the reference velocity, and
    write that into ``out`` (3,) (zeros without a drag model).

    The reference velocity, not the measured one, so that the compensation is feedforward
    and adds no negative damping to the loop. The one-step prediction subtracts it again
    (the model's drag), so the disturbance estimate corrects only what the model misses.
    """
    d = c.drag
    for j in range(3):
        out[j] = 0.0
    if d[0] == 0.0 and d[1] == 0.0 and d[2] == 0.0:
        return
    r = c.work[W_ROTATION:W_ROTATION + 9].reshape((3, 3))
    rotation_zyx(x[3], x[4], x[5], r)
    v = c.tables.velocity[k]
    for i in range(3):
        vb = r[0, i] * v[0] + r[1, i] * v[1] + r[2, i] * v[2]
        for j in range(3):
            out[j] += r[j, i] * d[i] * vb
    for j in range(3):
        a_cmd[j] += out[j]


@numba.njit(cache=True, inline="always")
def _predict_position(pos_law, g, cs, x, a_cmd, scale, drag):  # type: ignore[no-untyped-def]
    # the thrust actually commanded, after the limits, scales the whole force; the model's
    # drag takes back what its compensation added (else the estimate learns the drag too
    # and it is compensated twice)
    for ax in range(3):
        a_applied = scale * a_cmd[ax] + ((scale - 1.0) * g if ax == 2 else 0.0) - drag[ax]
        law_predict(pos_law, cs, CS_POS + AXIS_SLOTS * ax, x[ax], x[6 + ax], a_applied)


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _setpoints(c, k, x, angle_cmd, thrust, u_out):  # type: ignore[no-untyped-def]
    """Thrust and attitude (or body-rate) setpoints for an autopilot's inner loop."""
    u_out[0] = min(4.0 * c.max_rotor_thrust, max(4.0 * c.min_rotor_thrust, thrust))
    if c.output == OUTPUT_ATTITUDE:
        _attitude_setpoint(c, k, angle_cmd, u_out)
        return
    # Euler-rate command: the reference's own attitude motion plus a proportional
    # correction towards the commanded angles, then in body axes
    rates = c.work[W_RATES:W_RATES + 3]
    for i in range(3):
        rates[i] = c.tables.attitude[k, 3 + i] - c.rate_gain * _wrap(x[3 + i] - angle_cmd[i])
    body = c.work[W_BODY:W_BODY + 3]
    body_rates(x[3], x[4], rates, body)
    for i in range(3):
        u_out[1 + i] = min(c.max_rate, max(-c.max_rate, body[i]))
    _rate_budget(c, x, u_out)


@numba.njit(cache=True, inline="always")
def _attitude_setpoint(c, k, angle_cmd, u_out):  # type: ignore[no-untyped-def]
    """The attitude setpoint: the commanded angles plus ``c.attitude_lead`` s of the
    reference's own attitude rate.

    An autopilot's attitude loop follows its setpoint with a lag (about ``1/k_p``, the
    inverse of its proportional gain); a first-order lead ``η_cmd + τ η̇_ref`` undoes that
    lag for the reference's motion, which the setpoint alone would always trail. Roll and
    pitch stay within the tilt bound.
    """
    tau = c.attitude_lead
    tilt = c.max_tilt
    for i in range(3):
        a = angle_cmd[i] + tau * c.tables.attitude[k, 3 + i]
        u_out[1 + i] = min(tilt, max(-tilt, a)) if i < 2 else a


@numba.njit(cache=True, inline="always")
def _rate_budget(c, x, u_out):  # type: ignore[no-untyped-def]
    """Keep the body yaw-rate setpoint within ``c.yaw_rate_budget`` rad/s of the measured
    body yaw rate, and the roll- and pitch-rate setpoints within their angular-acceleration
    limits times ``c.tilt_rate_budget`` s of the measured ones.

    An autopilot's rate loop asks for a yaw moment in proportion to the yaw-rate error, and
    the yaw authority (rotor drag) is a small fraction of the roll/pitch one; an autopilot
    that clips each rotor on its own (RotorPy's ``cmd_ctbr``) then takes roll and pitch away
    with a saturated yaw. The budget is the yaw acceleration the rotors can give
    (``attitude_limits``) times a time (``CascadeSettings.yaw_budget_time``): a yaw-rate
    change the vehicle can make in that time. Roll and pitch have far more authority, but a
    rate error the proportional loop turns into more than it (the learned feedforward's
    start-up transients) clips rotors there too, and the collective thrust goes with them.
    """
    b = c.yaw_rate_budget
    tb = c.tilt_rate_budget
    if not (b < math.inf or tb < math.inf):
        return
    meas = c.work[W_MEASURED:W_MEASURED + 3]
    body_rates(x[3], x[4], x[9:12], meas)
    if b < math.inf:
        u_out[3] = min(meas[2] + b, max(meas[2] - b, u_out[3]))
    if tb < math.inf:
        for i in range(2):
            bi = c.attitude_limits[i, 1] * tb
            u_out[1 + i] = min(meas[i] + bi, max(meas[i] - bi, u_out[1 + i]))
