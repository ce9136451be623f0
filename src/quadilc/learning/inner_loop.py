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
The rotor lag is not modelled (the lifted model has no rotor state): the fit absorbs it as a
lower bandwidth.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc.control.cascade import OUTPUT_ATTITUDE
from quadilc.learning.drag import add_body_drag
from quadilc.plant.dynamics import PaperPlant
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.integrators import STATE_SIZES, plant_observe, plant_period, plant_reset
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
    """

    plant: PaperPlant
    mode: int
    angle_gain: np.ndarray
    rate_gain: np.ndarray
    drag: np.ndarray = np.zeros(3)
    rotor_limits: bool = False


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
        return InnerLoopModel(plant, mode, ac, cc, d, rotor_limits=True)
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
    each clipped to ``[min_rotor_thrust, max_rotor_thrust]`` (the model kernel's rule)."""
    p = plant
    j = np.array([p.Ix, p.Iy, p.Iz])
    gyro = np.cross(rates, rates * j)
    m = demand * j + gyro
    u2, u3, yaw = m[:, 0] / p.arm_length, m[:, 1] / p.arm_length, m[:, 2] / (
        4.0 * p.yaw_moment_coefficient)
    q = 0.25 * thrust
    f = np.clip(np.stack([q - 0.5 * u3 - yaw, q - 0.5 * u2 + yaw, q + 0.5 * u3 - yaw,
                          q + 0.5 * u2 + yaw], axis=1), p.min_rotor_thrust, p.max_rotor_thrust)
    given = np.stack([p.arm_length * (f[:, 3] - f[:, 1]), p.arm_length * (f[:, 2] - f[:, 0]),
                      p.yaw_moment_coefficient * (f[:, 1] + f[:, 3] - f[:, 0] - f[:, 2])],
                     axis=1)
    return (given - gyro) / j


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
def _through_rotors(p, thrust, wd, w, ceiling):  # type: ignore[no-untyped-def]
    """The collective thrust (N) the rotors give, and the body angular acceleration ``wd``
    (3,) rad/s² they give in place of the demanded one (overwritten), when the autopilot
    asks for ``thrust`` and ``wd`` at body rates ``w``: moments ``J ω̇ + ω × J ω`` allocated
    to the four rotors and each clipped to ``[min_rotor_thrust, ceiling]`` (what RotorPy's
    autopilot does, and any mixer without a priority scheme)."""
    jx, jy, jz = p.Ix, p.Iy, p.Iz
    gx = (jz - jy) * w[1] * w[2]  # (ω × J ω), the gyroscopic moment the law cancels
    gy = (jx - jz) * w[0] * w[2]
    gz = (jy - jx) * w[0] * w[1]
    f = np.empty(4)
    forces_from_input(thrust, (jx * wd[0] + gx) / p.arm_length,
                      (jy * wd[1] + gy) / p.arm_length, jz * wd[2] + gz,
                      p.yaw_moment_coefficient, f)
    clip_rotor_forces(f, p.min_rotor_thrust, ceiling)
    k = p.yaw_moment_coefficient
    wd[0] = (p.arm_length * (f[3] - f[1]) - gx) / jx
    wd[1] = (p.arm_length * (f[2] - f[0]) - gy) / jy
    wd[2] = (k * (f[1] + f[3] - f[0] - f[2]) - gz) / jz
    return f[0] + f[1] + f[2] + f[3]


@numba.njit(cache=True, inline="always")
def _attitude_acceleration(m, x, u, ceiling, out):  # type: ignore[no-untyped-def]
    """Euler-angle accelerations into ``out[9:12]`` of ``ω̇ = −a e_R − c ω`` (body axes),
    through the rotors' limits when ``m.rotor_limits``; the collective thrust applied, N."""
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
        thrust = _through_rotors(m.plant, u[0], wd, w, ceiling)
    euler_rates(phi, theta, wd[0] - h0, wd[1] - h1, wd[2] - h2, out[9:12])
    return thrust


@numba.njit(cache=True, inline="always")
def _derivative(m, x, u, ceiling, out):  # type: ignore[no-untyped-def]
    p = m.plant
    phi, theta, psi = x[3], x[4], x[5]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    u1 = u[0]
    if m.mode == OUTPUT_ATTITUDE:
        u1 = _attitude_acceleration(m, x, u, ceiling, out)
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


@implements(plant_period, InnerLoopModel)
def _inner_period(m, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    u = np.empty(4)
    for i in range(4):
        u[i] = u_cmd[i]
    u[0] = min(4.0 * ceiling, max(4.0 * m.plant.min_rotor_thrust, u[0]))
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xs = np.empty(12)
    for _ in range(n_sub):
        _derivative(m, x, u, ceiling, k1)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        _derivative(m, xs, u, ceiling, k2)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        _derivative(m, xs, u, ceiling, k3)
        for i in range(12):
            xs[i] = x[i] + dt * k3[i]
        _derivative(m, xs, u, ceiling, k4)
        for i in range(12):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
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
