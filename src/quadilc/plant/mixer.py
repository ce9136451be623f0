"""Between the paper's input ``u`` and the four rotor forces; limits and priority allocation.

Rotor numbering as the paper's ``u2 = F4 − F2`` (roll), ``u3 = F3 − F1`` (pitch) and
``u4 = M4 + M2 − M1 − M3`` with rotor drag moments ``M_i = k F_i``.
"""

from __future__ import annotations

import numba
import numpy as np

from quadilc._validate import array_shape
from quadilc.plant.params import QuadrotorParams


def mixer_matrix(yaw_moment_coefficient: float) -> np.ndarray:
    """``u = G F`` with F = [F1 F2 F3 F4] (N); shape (4, 4)."""
    k = yaw_moment_coefficient
    return np.array([[1.0, 1.0, 1.0, 1.0],
                     [0.0, -1.0, 0.0, 1.0],
                     [-1.0, 0.0, 1.0, 0.0],
                     [-k, k, -k, k]])


@numba.njit(cache=True, inline="always")
def input_forces(u1, u2, u3, u4, k):  # type: ignore[no-untyped-def]
    """Rotor forces (N) that produce the paper's input exactly (inverse of the mixer), as a
    4-tuple (registers: no allocation)."""
    yaw = u4 / (4.0 * k)
    return (0.25 * u1 - 0.5 * u3 - yaw, 0.25 * u1 - 0.5 * u2 + yaw,
            0.25 * u1 + 0.5 * u3 - yaw, 0.25 * u1 + 0.5 * u2 + yaw)


@numba.njit(cache=True, inline="always")
def forces_from_input(u1, u2, u3, u4, k, out):  # type: ignore[no-untyped-def]
    """Rotor forces (N) that produce the paper's input exactly, written into ``out`` (4,)."""
    f = input_forces(u1, u2, u3, u4, k)
    for i in range(4):
        out[i] = f[i]


@numba.njit(cache=True)
def allocate_with_priority(u, k, f_min, f_max, u_out):  # type: ignore[no-untyped-def]
    """The feasible input closest to ``u`` in priority order: thrust, then roll/pitch, then yaw.

    Thrust is clipped to ``[4 f_min, 4 f_max]``; the roll/pitch pair is scaled by the largest
    factor in [0, 1] that keeps every rotor inside ``[f_min, f_max]`` with zero yaw; then the yaw
    moment by the largest factor the remaining authority allows. Writes ``u_out`` (4,) and
    returns True when ``u`` was already feasible.
    """
    t = min(max(u[0], 4.0 * f_min), 4.0 * f_max)
    base = 0.25 * t
    # rotor i gets base + s*r_i + w*y_i; find the largest s then w keeping it in bounds
    r = (-0.5 * u[2], -0.5 * u[1], 0.5 * u[2], 0.5 * u[1])
    y = (-1.0, 1.0, -1.0, 1.0)
    yaw = u[3] / (4.0 * k)
    s = 1.0
    for i in range(4):
        if r[i] > 0.0:
            s = min(s, (f_max - base) / r[i])
        elif r[i] < 0.0:
            s = min(s, (f_min - base) / r[i])
    s = max(s, 0.0)
    w = 1.0
    for i in range(4):
        lvl = base + s * r[i]
        c = y[i] * yaw
        if c > 0.0:
            w = min(w, (f_max - lvl) / c)
        elif c < 0.0:
            w = min(w, (f_min - lvl) / c)
    w = max(w, 0.0)
    u_out[0] = t
    u_out[1] = s * u[1]
    u_out[2] = s * u[2]
    u_out[3] = w * u[3]
    return t == u[0] and s == 1.0 and w == 1.0


@numba.njit(cache=True, inline="always")
def clip_rotor_forces(f, f_min, f_max):  # type: ignore[no-untyped-def]
    """Clip each rotor force to its physical range in place."""
    for i in range(4):
        f[i] = min(max(f[i], f_min), f_max)


def rotor_forces(u: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """Rotor forces (..., 4) in N that produce ``u`` (..., 4) exactly, ignoring limits."""
    uu = array_shape("u", u, (4,))
    return uu @ np.linalg.inv(mixer_matrix(params.yaw_moment_coefficient)).T


def input_from_forces(forces: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """The paper's input (..., 4) produced by rotor forces (..., 4) in N."""
    ff = array_shape("forces", forces, (4,))
    return ff @ mixer_matrix(params.yaw_moment_coefficient).T


def allocate(u: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """:func:`allocate_with_priority` for one input vector (4,) with ``params``' limits."""
    uu = array_shape("u", u, (4,)).reshape(4)
    out = np.empty(4)
    allocate_with_priority(uu, params.yaw_moment_coefficient, params.min_rotor_thrust,
                           params.max_rotor_thrust, out)
    return out
