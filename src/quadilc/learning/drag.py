"""Rotor drag identified between trials, and the learning model plant that flies it.

A vehicle with rotor drag (RotorPy, the rigid-body plant) decelerates by about
``−R diag(d_x, d_y, d_z) Rᵀ v`` (Faessler, Franchi & Scaramuzza 2018; docs/plants.md).
The paper model the controllers are built on has none. Two things go wrong in learning
when the drag is left out:

* the mass fit of :mod:`quadilc.learning.identification` explains the drag with the one
  regressor it has, the thrust along the body z axis: on the lemniscate with the paper
  vehicle's drag it reads 0.95 kg for 0.8 kg (+19 %), and the lifted model is linearized
  about that wrong vehicle;
* the lifted model's plant has no velocity damping, so it predicts the wrong response to a
  feedforward change (a drag-damped vehicle responds less and later).

Here the mass and the drag are fitted together (:func:`identify_with_drag`): the same
structure and band as the mass-only fit,

    Δv / T + g e3 = (1 / m) · u1 r3 − d_xy R P_xy Rᵀ v − d_z R P_z Rᵀ v + b,

with P_xy, P_z the projections on the body x-y plane and z axis and b a constant per axis.
A drag coefficient that is not clearly positive (three standard errors) is taken as zero, so
a vehicle without drag keeps the mass-only fit's answer; the mass follows the same deadband
and bounds as there. :class:`DragModelPlant` is the paper model plus the identified drag as
a plant kernel bundle, which :func:`~quadilc.learning.lifted.linearize_closed_loop` differences
(no motor lag: the lifted model has no rotor state).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc._validate import positive
from quadilc.learning.filters import QFilter
from quadilc.learning.identification import (
    IdentificationSettings,
    VehicleEstimate,
    _accept,
    identify,
)
from quadilc.plant.dynamics import PaperPlant, state_derivative
from quadilc.plant.integrators import STATE_SIZES, plant_observe, plant_period, plant_reset
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rotations import rotation_zyx, rotations_zyx


class DragEstimate(NamedTuple):
    """The vehicle identified from one trial with its drag.

    Attributes:
        vehicle: mass and inertias (:class:`~quadilc.learning.identification.VehicleEstimate`).
        drag: body-frame linear drag per unit mass (d_x = d_y, d_z), 1/s, (3,); zeros where
            the data did not show drag clearly.
        drag_std: standard errors of (d_xy, d_z), 1/s, (2,).
    """

    vehicle: VehicleEstimate
    drag: np.ndarray
    drag_std: np.ndarray


class DragModelPlant(NamedTuple):
    """The paper model with body-frame linear drag (a plant kernel bundle, no motor lag).

    Attributes:
        plant: the paper model's parameters (its motor time constant is ignored).
        drag: (3,) d_x, d_y, d_z per unit mass, 1/s: ``a_drag = −R diag(d) Rᵀ v``.
    """

    plant: PaperPlant
    drag: np.ndarray


STATE_SIZES[DragModelPlant] = (12, 4)


@numba.njit(cache=True, inline="always")
def add_body_drag(d, x, out):  # type: ignore[no-untyped-def]
    """Add ``−R diag(d) Rᵀ v`` of the 12-state ``x`` onto the accelerations ``out[6:9]``."""
    if d[0] == 0.0 and d[1] == 0.0 and d[2] == 0.0:
        return
    r = np.empty((3, 3))
    rotation_zyx(x[3], x[4], x[5], r)
    for i in range(3):
        vb = r[0, i] * x[6] + r[1, i] * x[7] + r[2, i] * x[8]
        for j in range(3):
            out[6 + j] -= r[j, i] * d[i] * vb


@numba.njit(cache=True, inline="always")
def _derivative(m, x, u, d, out):  # type: ignore[no-untyped-def]
    state_derivative(x, u[0], u[1], u[2], u[3], d, m.plant, out)
    add_body_drag(m.drag, x, out)


@implements(plant_period, DragModelPlant)
def _drag_period(m, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    p = m.plant
    k = p.yaw_moment_coefficient
    f = np.empty(4)
    forces_from_input(u_cmd[0], u_cmd[1], u_cmd[2], u_cmd[3], k, f)
    clip_rotor_forces(f, p.min_rotor_thrust, ceiling)
    for i in range(4):
        f[i] *= efficiency[i]
        actuator[i] = f[i]
    u = np.empty(4)
    u[0] = f[0] + f[1] + f[2] + f[3]
    u[1] = f[3] - f[1]
    u[2] = f[2] - f[0]
    u[3] = k * (f[3] + f[1] - f[0] - f[2])
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xs = np.empty(12)
    for s in range(n_sub):
        _derivative(m, x, u, d_half[2 * s], k1)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        _derivative(m, xs, u, d_half[2 * s + 1], k2)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        _derivative(m, xs, u, d_half[2 * s + 1], k3)
        for i in range(12):
            xs[i] = x[i] + dt * k3[i]
        _derivative(m, xs, u, d_half[2 * s + 2], k4)
        for i in range(12):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return u


@implements(plant_observe, DragModelPlant)
def _drag_observe(m, x, out):  # type: ignore[no-untyped-def]
    for i in range(12):
        out[i] = x[i]


@implements(plant_reset, DragModelPlant)
def _drag_reset(m, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    for i in range(12):
        x[i] = state12[i]
    for i in range(4):
        actuator[i] = forces[i]


def identify_with_drag(states: np.ndarray, commands: np.ndarray, model: QuadrotorParams,
                       control_period: float, settings: IdentificationSettings | None = None
                       ) -> DragEstimate | None:
    """The vehicle's effective mass, inertias and body-frame linear drag from one trial.

    Args and the mass's acceptance as :func:`~quadilc.learning.identification.identify`
    (which gives the inertias, when ``settings.inertia``); None: too short to tell.
    ``states`` (N, 12) measured, ``commands`` (N, 4) the paper inputs commanded, T =
    ``control_period`` s. The translational fit is the one of the module docstring, both
    sides low-passed to ``settings.cutoff``; ``settings.edge`` s are dropped at each end.
    """
    s = settings or IdentificationSettings()
    dt = positive("control_period", control_period)
    base = identify(states, commands, model, dt, s)
    if base is None:
        return None
    states = np.asarray(states, dtype=float)
    commands = np.asarray(commands, dtype=float)
    n = min(states.shape[0], commands.shape[0])
    edge = int(round(s.edge / dt))
    keep = slice(edge, n - 1 - edge)
    band = QFilter(s.cutoff)

    def lowpass(x: np.ndarray) -> np.ndarray:
        return band.apply(x, dt)[keep]

    vel = states[:n, 6:9]
    acc = (vel[1:] - vel[:-1]) / dt                       # mean over period k, (n-1, 3)
    acc[:, 2] += model.gravity
    rot = rotations_zyx(0.5 * (states[:n - 1, 3:6] + states[1:n, 3:6]))
    v_mid = 0.5 * (vel[1:] + vel[:-1])
    vb = np.einsum("nji,nj->ni", rot, v_mid)              # body-frame velocity
    thrust = commands[:n - 1, :1] * rot[:, :, 2]          # u1 r3, world, N
    # world-frame drag directions for unit coefficients: −R P Rᵀ v
    d_xy = -np.einsum("nji,ni->nj", rot[:, :, :2], vb[:, :2])
    d_z = -rot[:, :, 2] * vb[:, 2:3]
    regs = [lowpass(r).reshape(-1) for r in (thrust, d_xy, d_z)]
    m = regs[0].size // 3
    cols = regs + [np.tile(np.eye(3)[i], m) for i in range(3)]
    x = np.stack(cols, axis=1)
    y = lowpass(acc).reshape(-1)
    sol, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ sol
    sigma2 = float(res @ res) / max(1, y.size - x.shape[1])
    cov = sigma2 * np.linalg.pinv(x.T @ x)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    drag_xy = float(sol[1]) if sol[1] > 3.0 * std[1] else 0.0
    drag_z = float(sol[2]) if sol[2] > 3.0 * std[2] else 0.0
    vehicle = base
    if drag_xy or drag_z:
        # refit the mass with the accepted drag removed from the target
        target = y - drag_xy * regs[1] - drag_z * regs[2]
        x1 = np.stack([regs[0]] + cols[3:], axis=1)
        sol1, *_ = np.linalg.lstsq(x1, target, rcond=None)
        res1 = target - x1 @ sol1
        sig1 = float(res1 @ res1) / max(1, y.size - x1.shape[1])
        se = math.sqrt(max(sig1 * float(np.linalg.pinv(x1.T @ x1)[0, 0]), 0.0))
        theta = float(sol1[0])
        rel = se / abs(theta) if theta != 0 else math.inf
        mass = _accept(1.0 / theta if theta > 0 else math.nan, model.mass, rel, s)
        vehicle = VehicleEstimate(mass, base.inertia, rel, math.sqrt(sig1), m,
                                  1.0 / theta if theta > 0 else math.nan)
    return DragEstimate(vehicle, np.array([drag_xy, drag_xy, drag_z]),
                        np.array([std[1], std[2]]))

