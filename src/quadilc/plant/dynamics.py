"""The paper's Newton–Euler equations of motion: the one definition of the physics.

State ``X = [x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (m, rad, m/s, rad/s; world frame, z up, Z-Y-X Euler
angles), input ``u = [u1 u2 u3 u4]`` (u1 total thrust N, u2 = F4 − F2 and u3 = F3 − F1 in N,
u4 yaw moment N·m), disturbance ``d = [dx dy dz dφ dθ dψ]`` (N, N·m) entering as −d/m and −d/I.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from quadilc._validate import array_shape
from quadilc.plant.params import QuadrotorParams

STATE_DIM = 12
INPUT_DIM = 4
DISTURBANCE_DIM = 6
STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi",
               "vx", "vy", "vz", "phi_dot", "theta_dot", "psi_dot")


class PaperPlant(NamedTuple):
    """The paper model's parameters as the compiled kernels read them (SI units).

    Built by :func:`paper_plant` from :class:`~quadilc.plant.params.QuadrotorParams`; the
    field meanings are that class's.
    """

    mass: float
    arm_length: float
    Ix: float
    Iy: float
    Iz: float
    gravity: float
    yaw_moment_coefficient: float
    min_rotor_thrust: float
    max_rotor_thrust: float
    motor_time_constant: float


def paper_plant(params: QuadrotorParams) -> PaperPlant:
    """The kernel bundle of ``params``."""
    return PaperPlant(*(float(getattr(params, f)) for f in PaperPlant._fields))


@numba.njit(cache=True, inline="always")
def derivative(x, u1, u2, u3, u4, d, p):  # type: ignore[no-untyped-def]
    """dX/dt as a 12-tuple; ``x`` the 12-state (an array or a 12-tuple), ``d`` the
    disturbance (6,), ``p`` a :class:`PaperPlant`. A tuple stays in registers: the RK4 stages
    of :mod:`quadilc.plant.integrators` allocate nothing."""
    m, arm, ix, iy, iz, g = p.mass, p.arm_length, p.Ix, p.Iy, p.Iz, p.gravity
    phi, theta, psi = x[3], x[4], x[5]
    p_dot, q_dot, r_dot = x[9], x[10], x[11]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return (x[6], x[7], x[8], p_dot, q_dot, r_dot,
            (cphi * sth * cpsi + sphi * spsi) * u1 / m - d[0] / m,
            (cphi * sth * spsi - sphi * cpsi) * u1 / m - d[1] / m,
            cphi * cth * u1 / m - g - d[2] / m,
            ((iy - iz) * q_dot * r_dot + u2 * arm) / ix - d[3] / ix,
            ((iz - ix) * p_dot * r_dot + u3 * arm) / iy - d[4] / iy,
            ((ix - iy) * q_dot * p_dot + u4) / iz - d[5] / iz)


@numba.njit(cache=True, inline="always")
def state_derivative(x, u1, u2, u3, u4, d, p, out):  # type: ignore[no-untyped-def]
    """Write dX/dt into ``out`` (shape (12,)); ``p`` is a :class:`PaperPlant`."""
    dx = derivative(x, u1, u2, u3, u4, d, p)
    for i in range(12):
        out[i] = dx[i]


@numba.njit(cache=True)
def _batch_derivatives(x, u, d, p, out):  # type: ignore[no-untyped-def]
    for i in range(x.shape[0]):
        state_derivative(x[i], u[i, 0], u[i, 1], u[i, 2], u[i, 3], d[i], p, out[i])


@dataclass(frozen=True)
class Quadrotor:
    """The paper's quadrotor model; holds parameters only, state is passed in."""

    params: QuadrotorParams

    def derivatives(self, state: np.ndarray, u: np.ndarray,
                    d: np.ndarray | None = None) -> np.ndarray:
        """dX/dt for ``state`` (..., 12), ``u`` (..., 4), ``d`` (..., 6); leading dims broadcast.

        Returns an array of the broadcast leading shape + (12,).
        """
        x = array_shape("state", state, (STATE_DIM,))
        uu = array_shape("u", u, (INPUT_DIM,))
        dd = np.zeros(DISTURBANCE_DIM) if d is None else array_shape("d", d, (DISTURBANCE_DIM,))
        lead = np.broadcast_shapes(x.shape[:-1], uu.shape[:-1], dd.shape[:-1])
        xb = np.ascontiguousarray(np.broadcast_to(x, lead + (STATE_DIM,))).reshape(-1, STATE_DIM)
        ub = np.ascontiguousarray(np.broadcast_to(uu, lead + (INPUT_DIM,))).reshape(-1, INPUT_DIM)
        db = np.ascontiguousarray(
            np.broadcast_to(dd, lead + (DISTURBANCE_DIM,))).reshape(-1, DISTURBANCE_DIM)
        out = np.empty_like(xb)
        _batch_derivatives(xb, ub, db, paper_plant(self.params), out)
        return out.reshape(lead + (STATE_DIM,))

    def hover_input(self) -> np.ndarray:
        """The input that holds a level hover without disturbance: ``[m g, 0, 0, 0]``."""
        return np.array([self.params.weight, 0.0, 0.0, 0.0])
