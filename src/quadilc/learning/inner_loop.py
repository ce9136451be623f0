"""Learning around an inner loop the learner does not own: the loop identified from data.

When a controller commands setpoints (thrust and body rates, or thrust and attitude) to an
autopilot whose gains it does not know (:mod:`quadilc.sim.autopilot`, RotorPy's
``cmd_ctbr`` / ``cmd_ctatt``), the lifted model of the flown loop needs a model of that
inner loop. It is identified from the flown trial by least squares, per axis:

- attitude setpoints, in body axes: ``ω̇ = −a e_R − c ω``, with ω the body rates and
  ``e_R = vee(½ (R_spᵀ R − Rᵀ R_sp))`` the attitude past its setpoint (Lee et al. 2010).
  That is the structure of RotorPy's ``cmd_ctatt`` (an attitude PD on SO(3)) and of common
  autopilots (an attitude P in body axes feeding a rate loop). Written per Euler angle
  (``η̈ = a (η_sp − η) − c η̇``, as before) it missed the coupling of roll, pitch and yaw
  at a tilt: at 0.45 rad of roll a yaw error is also a pitch error to the body, which the
  stiff pitch loop corrects, and the Euler-axis fit read RotorPy's (310, 57) roll/pitch
  gains as (45–67, 9–14);
- rate setpoints, per Euler axis: ``η̈ = c (η̇_sp − η̇)`` with η̇_sp the commanded body
  rates as Euler-angle rates at the measured attitude.

ω̇ and η̈ are the change of the measured rate over a period. The model plant
(:class:`InnerLoopModel`) flies the paper's translational equations with the thrust
commanded, the identified drag and these angular dynamics; the learning linearization uses
it in place of the controller's moment-level model. Nothing about the autopilot is assumed
but that its loop is roughly second order per axis; its bandwidth and damping are measured.

For attitude setpoints the loop is also fitted through the rotors' limits (the demanded
moments allocated to the four rotors of the learner's vehicle model, each clipped) and then
with the rotors' first-order lag, each kept only where it explains the flight better
(:func:`identify_model`; docs/learning.md). With a lag the learner's lifted model carries
the four rotor forces as states (:func:`linearize_lagged`); the 12-state kernel
(``plant_period``) flies the rotors at their command.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc.control.cascade import OUTPUT_ATTITUDE
from quadilc.learning.drag import add_body_drag
from quadilc.learning.lifted import LTVModel, _controller_jacobian, read_only
from quadilc.plant.dynamics import PaperPlant
from quadilc.plant.integrators import STATE_SIZES, plant_observe, plant_period, plant_reset
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.rotations import body_rates, euler_rates, rotation_zyx, rotations_zyx


class InnerLoopModel(NamedTuple):
    """The controller's model of vehicle + unknown inner loop (a plant kernel bundle).

    Attributes:
        plant: the paper model's parameters (translational dynamics, thrust limits).
        mode: OUTPUT_RATES or OUTPUT_ATTITUDE (what the commands are).
        angle_gain: (3,) a per body axis, 1/s² (attitude setpoints).
        rate_gain: (3,) c per axis (body axes for attitude setpoints, Euler axes for rate
            setpoints), 1/s.
        drag: (3,) body-frame linear drag per unit mass (d_x, d_y, d_z), 1/s, identified by
            :func:`identify_drag` (``a_drag = −R diag(d) Rᵀ v``; zeros: none).
        rotor_limits: attitude setpoints: the loop's demanded angular acceleration acts
            through the rotors, each clipped to its thrust range (:func:`applied_through_rotors`),
            and the collective thrust is what the clipped rotors give.
        rotor_lag: with ``rotor_limits``, the rotors' first-order time constant, s,
            identified from the flight (0: none). The 12-state kernel ignores it; the
            learner's lifted model then carries the four rotor forces as states
            (:func:`linearize_lagged`).
    """

    plant: PaperPlant
    mode: int
    angle_gain: np.ndarray
    rate_gain: np.ndarray
    drag: np.ndarray = np.zeros(3)
    rotor_limits: bool = False
    rotor_lag: float = 0.0


STATE_SIZES[InnerLoopModel] = (12, 4)


def identify(states: np.ndarray, commands: np.ndarray, mode: int, control_period: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``(a, c)`` per axis (3,) each from measured ``states`` (N, 12) and the
    ``commands`` (N, 4) the controller issued (setpoints in columns 1..3), the loop taken
    as unclipped.

    Attitude setpoints: per body axis, ``ω̇ = −a e_R − c ω`` (the module docstring); rate
    setpoints: per Euler axis, ``η̈ = c (η̇_sp − η̇)``."""
    t = control_period
    if mode == OUTPUT_ATTITUDE:
        err, w_mid, acc = _attitude_samples(states, commands, t)
        a, c = _fit_per_axis(np.stack([-err, -w_mid], axis=2), acc)
        return a, c
    rate = states[:, 9:12]
    acc = (rate[1:] - rate[:-1]) / t
    sp = _euler_rate_setpoints(states[:-1], commands[:-1])
    c = _fit_per_axis((sp - rate[:-1])[:, :, None], acc)[0]
    return np.zeros(3), c


def identify_model(states: np.ndarray, commands: np.ndarray, mode: int,
                   control_period: float, plant: PaperPlant,
                   drag: np.ndarray | None = None) -> InnerLoopModel:
    """The model plant of the inner loop flown in ``states`` (N, 12) with ``commands``
    (N, 4): :func:`identify`'s fit on ``plant`` (the learner's model of the vehicle, its
    rotor limits), with ``drag`` (3,) 1/s (None: none).

    Attitude setpoints are also fitted through the rotors' limits
    (:func:`applied_through_rotors`); that model is kept when it explains the measured
    angular accelerations better than the unclipped one. A stiff autopilot on a vehicle of
    little angular authority asks for more than the rotors give whenever the attitude is a
    few degrees off (RotorPy's 310 1/s² on the paper vehicle, I_x = 0.042 kg m²): fitted
    unclipped, the shortfall reads as a softer loop (126 1/s² for 310), which then
    under-responds wherever the rotors are not clipped. An autopilot that allocates by
    priority or bounds its rate setpoints (:mod:`quadilc.sim.autopilot`) is not clipped
    that way, and keeps the unclipped fit."""
    a, c = identify(states, commands, mode, control_period)
    d = np.zeros(3) if drag is None else np.asarray(drag, dtype=float)
    if mode != OUTPUT_ATTITUDE:
        return InnerLoopModel(plant, mode, a, c, d, rotor_limits=False)
    err, w, acc = _attitude_samples(states, commands, control_period)
    thrust = commands[:-1, 0]
    good = (np.all(np.isfinite(err), axis=1) & np.all(np.isfinite(w), axis=1)
            & np.all(np.isfinite(acc), axis=1) & np.isfinite(thrust))
    if np.count_nonzero(good) < 10:
        return InnerLoopModel(plant, mode, a, c, d, rotor_limits=False)
    err, w, acc, thrust = err[good], w[good], acc[good], thrust[good]
    free = float(np.sum((acc + a * err + c * w) ** 2))
    ac, cc, clipped = _fit_through_rotors(plant, (a, c), thrust, (err, w), acc)
    if clipped < free:
        limited = InnerLoopModel(plant, mode, ac, cc, d, rotor_limits=True)
        return identify_rotor_lag(limited, states, commands, control_period)
    return InnerLoopModel(plant, mode, a, c, d, rotor_limits=False)


def _attitude_samples(states: np.ndarray, commands: np.ndarray, t: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per period (N − 1 rows, (3,) each): the attitude error past the setpoint and the
    body rates, each the mean of the period's ends, and the body angular acceleration
    (change of the body rates over the period, rad/s²)."""
    # the law is linear in (e_R, ω): the mean of ω̇ over a period is the law at their
    # means, taken as the mean of the ends (the setpoint held); regressors at the
    # period's start instead read RotorPy's 310 1/s² as 232 on a synthetic flight
    w = body_rates_of(states)
    sp = commands[:-1, 1:4]
    err = 0.5 * (attitude_errors(states[:-1, 3:6], sp) + attitude_errors(states[1:, 3:6], sp))
    return err, 0.5 * (w[:-1] + w[1:]), (w[1:] - w[:-1]) / t


def applied_through_rotors(plant: PaperPlant, thrust: np.ndarray, demand: np.ndarray,
                           rates: np.ndarray) -> np.ndarray:
    """The body angular accelerations (N, 3), rad/s², the rotors give when an autopilot asks
    for collective ``thrust`` (N,) N and angular accelerations ``demand`` (N, 3) at body
    ``rates`` (N, 3) rad/s: the moments ``J ω̇ + ω × J ω`` allocated to the four rotors,
    each clipped to ``[min_rotor_thrust, max_rotor_thrust]`` (the model kernel's own rule,
    :func:`_commanded_forces` then :func:`_given_by`)."""
    out = np.empty((np.shape(thrust)[0], 3))
    _applied_rows(plant, np.ascontiguousarray(thrust, dtype=float),
                  np.ascontiguousarray(demand, dtype=float),
                  np.ascontiguousarray(rates, dtype=float), out)
    return out


def _fit_through_rotors(plant: PaperPlant, start: tuple[np.ndarray, np.ndarray],
                        thrust: np.ndarray, regressors: tuple[np.ndarray, np.ndarray],
                        acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``(a, c)`` (3,) each minimizing the squared miss of the measured ``acc`` (N, 3) by
    the law's demand ``−a e − c ω`` (``regressors`` = (e, ω), (N, 3) each) after the rotors'
    limits (:func:`applied_through_rotors`), from the unclipped fit ``start``; and that
    squared miss ((rad/s²)², inf when the fit failed)."""
    from scipy.optimize import least_squares

    err, w = regressors
    scale = np.maximum(np.concatenate(start), 1e-3)

    def miss(theta: np.ndarray) -> np.ndarray:
        g = theta * scale
        return (applied_through_rotors(plant, thrust, -g[:3] * err - g[3:] * w, w)
                - acc).ravel()

    found = least_squares(miss, np.ones(6), bounds=(0.0, np.inf), diff_step=1e-4)
    if not (found.success and np.all(np.isfinite(found.x))):
        return start[0], start[1], math.inf
    g = found.x * scale
    return g[:3], g[3:], float(np.sum(found.fun ** 2))


def _fit_per_axis(regressors: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per axis i, the nonnegative least-squares-then-clipped coefficients of
    ``target[:, i] ≈ regressors[:, i, :] @ coef`` over the finite samples; one (3,) array
    per regressor."""
    coefs = np.zeros((regressors.shape[2], 3))
    for i in range(3):
        x, y = regressors[:, i, :], target[:, i]
        good = np.all(np.isfinite(x), axis=1) & np.isfinite(y)
        coef, *_ = np.linalg.lstsq(x[good], y[good], rcond=None)
        coefs[:, i] = np.maximum(coef, 0.0)
    return tuple(coefs)


def body_rates_of(states: np.ndarray) -> np.ndarray:
    """Body rates ``[p q r]`` (N, 3), rad/s, of 12-states (N, 12) (Euler angles and rates)."""
    phi, theta = states[:, 3], states[:, 4]
    dphi, dtheta, dpsi = states[:, 9], states[:, 10], states[:, 11]
    return np.stack([dphi - np.sin(theta) * dpsi,
                     np.cos(phi) * dtheta + np.sin(phi) * np.cos(theta) * dpsi,
                     -np.sin(phi) * dtheta + np.cos(phi) * np.cos(theta) * dpsi], axis=1)


def attitude_errors(angles: np.ndarray, setpoints: np.ndarray) -> np.ndarray:
    """Body-frame attitude errors ``e_R = vee(½ (R_spᵀ R − Rᵀ R_sp))`` (N, 3), of Z-Y-X
    ``angles`` from ``setpoints`` (N, 3), rad: the attitude past its setpoint, about each
    body axis (≈ the rotation angle when small; Lee et al. 2010, RotorPy's cmd_ctatt)."""
    r, rd = rotations_zyx(angles), rotations_zyx(setpoints)
    s = 0.5 * (np.einsum("nki,nkj->nij", rd, r) - np.einsum("nki,nkj->nij", r, rd))
    return np.stack([-s[:, 1, 2], s[:, 0, 2], -s[:, 0, 1]], axis=1)


def identify_drag(states: np.ndarray, commands: np.ndarray, mass: float, gravity: float,
                  control_period: float) -> np.ndarray:
    """Least-squares body-frame linear drag per unit mass (d_x = d_y, d_z), 1/s, (3,), from
    the measured ``states`` (N, 12) and the thrust the controller commanded (``commands``
    (N, 4), N in column 0).

    The residual of the measured acceleration (velocity change over a period) after the
    commanded thrust along the body z axis and gravity, in body axes, is regressed on the
    body velocity: in-plane on ``v_x, v_y`` with one coefficient (a symmetric rotor), along
    z on ``v_z``, each with an offset (a thrust-scale or constant-force error would
    otherwise leak into the drag). Negative fits (no drag seen) give 0.
    """
    t = control_period
    x = states[:-1]
    acc = (states[1:, 6:9] - x[:, 6:9]) / t
    rot = rotations_zyx(x[:, 3:6])
    thrust = commands[:-1, 0] / mass
    resid = acc - rot[:, :, 2] * thrust[:, None]
    resid[:, 2] += gravity
    v_mid = 0.5 * (states[1:, 6:9] + x[:, 6:9])
    vb = np.einsum("nji,nj->ni", rot, v_mid)
    ab = np.einsum("nji,nj->ni", rot, resid)
    good = np.all(np.isfinite(vb), axis=1) & np.all(np.isfinite(ab), axis=1)
    vb, ab = vb[good], ab[good]
    out = np.zeros(3)
    if vb.shape[0] < 10:
        return out
    one = np.ones(vb.shape[0])
    reg_xy = np.stack([np.concatenate([vb[:, 0], vb[:, 1]]),
                       np.concatenate([one, np.zeros_like(one)]),
                       np.concatenate([np.zeros_like(one), one])], axis=1)
    coef_xy, *_ = np.linalg.lstsq(reg_xy, np.concatenate([ab[:, 0], ab[:, 1]]), rcond=None)
    coef_z, *_ = np.linalg.lstsq(np.stack([vb[:, 2], one], axis=1), ab[:, 2], rcond=None)
    out[0] = out[1] = max(-float(coef_xy[0]), 0.0)
    out[2] = max(-float(coef_z[0]), 0.0)
    return out


def _euler_rate_setpoints(states: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """The commanded body rates as Euler-angle rates at the measured attitude, (N, 3)."""
    phi, theta = states[:, 3], states[:, 4]
    p, q, r = commands[:, 1], commands[:, 2], commands[:, 3]
    sf, cf, tt, ct = np.sin(phi), np.cos(phi), np.tan(theta), np.cos(theta)
    return np.stack([p + sf * tt * q + cf * tt * r, cf * q - sf * r, (sf * q + cf * r) / ct],
                    axis=1)


@numba.njit(cache=True, inline="always")
def _commanded_forces(p, thrust, wd, w, ceiling, f):  # type: ignore[no-untyped-def]
    """The rotor forces (4,) N, into ``f``, an autopilot commands for collective ``thrust``
    and body angular acceleration ``wd`` (3,) at body rates ``w``: the moments
    ``J ω̇ + ω × J ω`` allocated to the four rotors, each clipped to
    ``[min_rotor_thrust, ceiling]`` (what RotorPy's autopilot does, and any mixer without
    a priority scheme)."""
    jx, jy, jz = p.Ix, p.Iy, p.Iz
    forces_from_input(thrust, (jx * wd[0] + (jz - jy) * w[1] * w[2]) / p.arm_length,
                      (jy * wd[1] + (jx - jz) * w[0] * w[2]) / p.arm_length,
                      jz * wd[2] + (jy - jx) * w[0] * w[1], p.yaw_moment_coefficient, f)
    clip_rotor_forces(f, p.min_rotor_thrust, ceiling)


@numba.njit(cache=True, inline="always")
def _given_by(p, f, w, wd):  # type: ignore[no-untyped-def]
    """The body angular acceleration (3,) rad/s², into ``wd``, and the collective thrust
    (N, returned) that rotor forces ``f`` (4,) N give at body rates ``w``."""
    k = p.yaw_moment_coefficient
    wd[0] = (p.arm_length * (f[3] - f[1]) - (p.Iz - p.Iy) * w[1] * w[2]) / p.Ix
    wd[1] = (p.arm_length * (f[2] - f[0]) - (p.Ix - p.Iz) * w[0] * w[2]) / p.Iy
    wd[2] = (k * (f[1] + f[3] - f[0] - f[2]) - (p.Iy - p.Ix) * w[0] * w[1]) / p.Iz
    return f[0] + f[1] + f[2] + f[3]


@numba.njit(cache=True)
def _applied_rows(p, thrust, demand, rates, out):  # type: ignore[no-untyped-def]
    """:func:`applied_through_rotors`, row by row, into ``out`` (N, 3)."""
    f = np.empty(4)
    wd = np.empty(3)
    for n in range(thrust.shape[0]):
        _commanded_forces(p, thrust[n], demand[n], rates[n], p.max_rotor_thrust, f)
        _given_by(p, f, rates[n], wd)
        for i in range(3):
            out[n, i] = wd[i]


@numba.njit(cache=True, inline="always")
def _attitude_acceleration(m, x, u, ceiling, lagged, out):  # type: ignore[no-untyped-def]
    """Euler-angle accelerations into ``out[9:12]`` of ``ω̇ = −a e_R − c ω`` (body axes),
    through the rotors' limits when ``m.rotor_limits`` (and, ``lagged``, from the rotor
    forces ``x[12:16]``, N, whose rates go into ``out[12:16]``); the collective thrust
    applied, N."""
    phi, theta = x[3], x[4]
    r = np.empty((3, 3))
    rd = np.empty((3, 3))
    rotation_zyx(phi, theta, x[5], r)
    rotation_zyx(u[1], u[2], u[3], rd)
    err = np.empty(3)
    for i, j, sign in ((1, 2, -1.0), (0, 2, 1.0), (0, 1, -1.0)):
        s = 0.0
        for k in range(3):
            s += rd[k, i] * r[k, j] - r[k, i] * rd[k, j]
        err[3 - i - j] = sign * 0.5 * s
    w = np.empty(3)
    body_rates(phi, theta, x[9:12], w)
    # ω̇ = W η̈ + Ẇ η̇: the second term, then η̈ = W⁻¹ (ω̇ − Ẇ η̇)
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    dphi, dth, dpsi = x[9], x[10], x[11]
    h0 = -ct * dth * dpsi
    h1 = -sf * dphi * dth + cf * ct * dphi * dpsi - sf * st * dth * dpsi
    h2 = -cf * dphi * dth - sf * ct * dphi * dpsi - cf * st * dth * dpsi
    wd = np.empty(3)
    for i in range(3):
        wd[i] = -m.angle_gain[i] * err[i] - m.rate_gain[i] * w[i]
    thrust = u[0]
    if m.rotor_limits:
        f = np.empty(4)
        _commanded_forces(m.plant, u[0], wd, w, ceiling, f)
        if lagged:
            # the rotors follow their command with a first-order lag
            for i in range(4):
                out[12 + i] = (f[i] - x[12 + i]) / m.rotor_lag
                f[i] = x[12 + i]
        thrust = _given_by(m.plant, f, w, wd)
    euler_rates(phi, theta, wd[0] - h0, wd[1] - h1, wd[2] - h2, out[9:12])
    return thrust


@numba.njit(cache=True, inline="always")
def _derivative(m, x, u, ceiling, lagged, out):  # type: ignore[no-untyped-def]
    p = m.plant
    phi, theta, psi = x[3], x[4], x[5]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    u1 = u[0]
    if m.mode == OUTPUT_ATTITUDE:
        u1 = _attitude_acceleration(m, x, u, ceiling, lagged, out)
    else:
        sp = np.empty(3)
        euler_rates(phi, theta, u[1], u[2], u[3], sp)
        for i in range(3):
            out[9 + i] = m.rate_gain[i] * (sp[i] - x[9 + i])
    for i in range(6):
        out[i] = x[6 + i]
    out[6] = (cphi * sth * cpsi + sphi * spsi) * u1 / p.mass
    out[7] = (cphi * sth * spsi - sphi * cpsi) * u1 / p.mass
    out[8] = cphi * cth * u1 / p.mass - p.gravity
    add_body_drag(m.drag, x, out)


@numba.njit(cache=True, inline="always")
def _rk4(m, x, u, ceiling, dt, n_sub, lagged):  # type: ignore[no-untyped-def]
    """``n_sub`` RK4 steps of ``dt`` s of the model with the command ``u`` held, on ``x``:
    the 12-state, or (``lagged``) the 12-state then the four rotor forces, N."""
    size = 16 if lagged else 12
    k1 = np.zeros(16)
    k2 = np.zeros(16)
    k3 = np.zeros(16)
    k4 = np.zeros(16)
    xs = np.empty(size)
    for _ in range(n_sub):
        _derivative(m, x, u, ceiling, lagged, k1)
        for i in range(size):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        _derivative(m, xs, u, ceiling, lagged, k2)
        for i in range(size):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        _derivative(m, xs, u, ceiling, lagged, k3)
        for i in range(size):
            xs[i] = x[i] + dt * k3[i]
        _derivative(m, xs, u, ceiling, lagged, k4)
        for i in range(size):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@numba.njit(cache=True, inline="always")
def _held(m, u_cmd, ceiling):  # type: ignore[no-untyped-def]
    u = np.empty(4)
    for i in range(4):
        u[i] = u_cmd[i]
    u[0] = min(4.0 * ceiling, max(4.0 * m.plant.min_rotor_thrust, u[0]))
    return u


@implements(plant_period, InnerLoopModel)
def _inner_period(m, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    # the 12-state model: the rotors follow their command at once
    u = _held(m, u_cmd, ceiling)
    _rk4(m, x, u, ceiling, dt, n_sub, False)
    return u


@implements(plant_observe, InnerLoopModel)
def _inner_observe(m, x, out):  # type: ignore[no-untyped-def]
    for i in range(12):
        out[i] = x[i]


@implements(plant_reset, InnerLoopModel)
def _inner_reset(m, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    for i in range(12):
        x[i] = state12[i]
    for i in range(4):
        actuator[i] = forces[i]


# ---- the rotor lag: identified, and carried as four states of the lifted model


@numba.njit(cache=True)
def _rotor_track(m, states, commands, ceiling, dt, n_sub, rotors, predicted):  # type: ignore[no-untyped-def]
    """Along a flown trial (``states`` (N, 12), ``commands`` (N, 4)): the rotor forces
    ``rotors`` (N, 4), N, the lagged model carries from period to period with the plant
    state reset to the measured one each period (the first at the command's own forces),
    and the 12-state each period then predicts, ``predicted`` (N − 1, 12)."""
    n = states.shape[0]
    x = np.empty(16)
    w = np.empty(3)
    wd = np.zeros(3)
    f = np.empty(4)
    body_rates(states[0, 3], states[0, 4], states[0, 9:12], w)
    _commanded_forces(m.plant, commands[0, 0], wd, w, ceiling, f)
    for i in range(4):
        rotors[0, i] = f[i]
    for k in range(n - 1):
        for i in range(12):
            x[i] = states[k, i]
        for i in range(4):
            x[12 + i] = rotors[k, i]
        _rk4(m, x, _held(m, commands[k], ceiling), ceiling, dt, n_sub, True)
        finite = True
        for i in range(16):
            finite = finite and math.isfinite(x[i])
        for i in range(4):
            rotors[k + 1, i] = x[12 + i] if finite else rotors[k, i]
        for i in range(12):
            predicted[k, i] = x[i]


def _track(model: InnerLoopModel, states: np.ndarray, commands: np.ndarray,
           control_period: float, n_sub: int = 10) -> tuple[np.ndarray, np.ndarray]:
    n = states.shape[0]
    rotors, predicted = np.zeros((n, 4)), np.zeros((max(n - 1, 0), 12))
    _rotor_track(model, np.ascontiguousarray(states, dtype=float),
                 np.ascontiguousarray(commands, dtype=float), model.plant.max_rotor_thrust,
                 control_period / n_sub, n_sub, rotors, predicted)
    return rotors, predicted


def identify_rotor_lag(model: InnerLoopModel, states: np.ndarray, commands: np.ndarray,
                       control_period: float) -> InnerLoopModel:
    """``model`` (attitude setpoints, ``rotor_limits``) refitted with the rotors' lag: the
    gains and the time constant (s) minimizing the squared miss of the measured body rates
    one period ahead, the rotor forces carried from period to period (:func:`_rotor_track`).
    The lag is kept when it predicts the flight better than the rotors following at once.

    A rotor's speed follows its command with a lag (RotorPy's motors: a first-order time
    constant; 30 ms is typical): behind a stiff attitude loop that lag is not fast against
    the loop (57 1/s of rate damping against 1/0.03 s) and no second-order fit absorbs it.
    """
    from scipy.optimize import least_squares

    if model.mode != OUTPUT_ATTITUDE or not model.rotor_limits:
        return model
    w_meas = body_rates_of(states[1:])
    good = np.all(np.isfinite(w_meas), axis=1) & np.all(np.isfinite(states[:-1]), axis=1)
    if np.count_nonzero(good) < 10:
        return model
    scale = np.concatenate([np.maximum(model.angle_gain, 1e-3),
                            np.maximum(model.rate_gain, 1e-3), [0.01]])

    def candidate(theta: np.ndarray) -> InnerLoopModel:
        g = theta * scale
        return model._replace(angle_gain=g[:3], rate_gain=g[3:6], rotor_lag=float(g[6]))

    def miss(theta: np.ndarray) -> np.ndarray:
        _, pred = _track(candidate(theta), states, commands, control_period)
        r = (body_rates_of(pred) - w_meas)[good] / control_period
        return np.nan_to_num(r, nan=1e3, posinf=1e3, neginf=-1e3).ravel()

    # no lag: the rotors at their command within one RK4 step (stiff, the model's floor)
    base = float(np.sum(miss(np.array([1.0, 1, 1, 1, 1, 1, 0.1])) ** 2))
    found = least_squares(miss, np.array([1.0, 1, 1, 1, 1, 1, 2.0]),
                          bounds=(np.array([0.0] * 6 + [0.2]), np.inf), diff_step=1e-3)
    if not (found.success and np.all(np.isfinite(found.x))) or float(
            np.sum(found.fun ** 2)) >= base:
        return model
    return candidate(found.x)


@numba.njit(cache=True)
def _lagged_range(ctrl, trajectory, layout, m, period, a_out, b_out):  # type: ignore[no-untyped-def]
    """The lifted model's Jacobians along the trial with the rotor forces as states:
    ``z = [12-state, rotor forces (4), carried controller state]``; ``trajectory`` =
    (measured states (N, 12), controller states, feedforward (N, F), rotor forces (N, 4)),
    ``layout`` = (carried, slot_of), ``period`` = (rotor ceiling N, RK4 step s, steps).
    The controller's step by finite differences, then the lagged model's period (16 states
    and the command) by finite differences, chained."""
    states, cstates, ffs, rotors = trajectory
    carried, slot_of = layout
    ceiling, dt, n_sub = period
    nc = carried.shape[0]
    n_ctrl = 12 + nc
    mf = ffs.shape[1]
    x = np.empty(12)
    cs = np.empty(cstates.shape[1])
    ff = np.empty(mf)
    u = np.empty(4)
    u_base = np.empty(4)
    jac = np.empty((4 + nc, n_ctrl + mf))
    work = (x, cs, ff, u, u_base)
    tangent = np.empty((16, 20))
    z = np.empty(16)
    base = np.empty(16)
    uu = np.empty(4)
    for k in range(states.shape[0]):
        _controller_jacobian(ctrl, k, (states[k], cstates[k], ffs[k]), carried, work, jac)
        for j in range(21):
            for i in range(12):
                z[i] = states[k, i]
            for i in range(4):
                z[12 + i] = rotors[k, i]
                uu[i] = u_base[i]
            h = 0.0
            if j > 0:
                jj = j - 1
                if jj < 16:
                    h = 1e-6 * max(1.0, abs(z[jj]))
                    z[jj] += h
                else:
                    h = 1e-6 * max(1.0, abs(uu[jj - 16]))
                    uu[jj - 16] += h
            _rk4(m, z, _held(m, uu, ceiling), ceiling, dt, n_sub, True)
            if j == 0:
                for i in range(16):
                    base[i] = z[i]
            else:
                for i in range(16):
                    tangent[i, j - 1] = (z[i] - base[i]) / h
        for i in range(16):
            for j in range(n_ctrl + mf):
                s = 0.0
                for q in range(4):
                    s += tangent[i, 16 + q] * jac[q, j]
                if j < 12:
                    a_out[k, i, j] = tangent[i, j] + s
                elif j < n_ctrl:
                    a_out[k, i, 4 + j] = s
                else:
                    b_out[k, i, j - n_ctrl] = s
            for r in range(4):
                a_out[k, i, 12 + r] = tangent[i, 12 + r]
        for i in range(nc):
            for j in range(n_ctrl + mf):
                if j < 12:
                    a_out[k, 16 + i, j] = jac[4 + i, j]
                elif j < n_ctrl:
                    a_out[k, 16 + i, 4 + j] = jac[4 + i, j]
                else:
                    b_out[k, 16 + i, j - n_ctrl] = jac[4 + i, j]


def linearize_lagged(controller, states: np.ndarray, cstates: np.ndarray,  # type: ignore[no-untyped-def]
                     feedforward: np.ndarray, commands: np.ndarray, model: InnerLoopModel,
                     plant_substeps: int = 10) -> LTVModel:
    """The lifted model (:class:`~quadilc.learning.lifted.LTVModel`) of ``controller``'s
    loop through the inner loop ``model`` with its rotor lag, along a trial (``states``
    (N, 12), ``cstates`` (N, C), ``feedforward`` (N, F), ``commands`` (N, 4)): as
    :func:`~quadilc.learning.lifted.linearize_closed_loop`, with the four rotor forces
    (N) as states after the 12-state, at the values the model carries along the trial
    (:func:`_rotor_track`). ``z[:3]`` is still the position, which is all a law reads."""
    carried = controller.carried_state
    n_steps = states.shape[0]
    nc = len(carried)
    n = 16 + nc
    a = np.zeros((n_steps, n, n))
    b = np.zeros((n_steps, n, feedforward.shape[1]))
    cst = read_only(cstates, float)
    slot_of = np.full(cst.shape[1], -1, dtype=np.int64)
    slot_of[carried] = 12 + np.arange(nc)
    rotors, _ = _track(model, states, commands, controller.control_period, plant_substeps)
    trajectory = (read_only(states, float), cst, read_only(feedforward, float), rotors)
    period = (float(model.plant.max_rotor_thrust),
              controller.control_period / plant_substeps, plant_substeps)
    _lagged_range(controller.bundle, trajectory, (np.asarray(carried, dtype=np.int64), slot_of),
                  model, period, a, b)
    return LTVModel(a, b)
