"""Z-Y-X Euler angles, rotation matrices and body rates (docs/conventions.md), compiled."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def rotation_zyx(phi, theta, psi, r):  # type: ignore[no-untyped-def]
    """Body-to-world rotation ``R = Rz(ψ) Ry(θ) Rx(φ)`` into ``r`` (3, 3)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    r[0, 0] = ct * cp
    r[0, 1] = sf * st * cp - cf * sp
    r[0, 2] = cf * st * cp + sf * sp
    r[1, 0] = ct * sp
    r[1, 1] = sf * st * sp + cf * cp
    r[1, 2] = cf * st * sp - sf * cp
    r[2, 0] = -st
    r[2, 1] = sf * ct
    r[2, 2] = cf * ct


@numba.njit(cache=True, inline="always")
def body_rates(phi, theta, euler_rates, out):  # type: ignore[no-untyped-def]
    """Body rates ``[p q r]`` (rad/s) from the angles and their rates ``[φ̇ θ̇ ψ̇]``."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    out[0] = euler_rates[0] - st * euler_rates[2]
    out[1] = cf * euler_rates[1] + sf * ct * euler_rates[2]
    out[2] = -sf * euler_rates[1] + cf * ct * euler_rates[2]


@numba.njit(cache=True, inline="always")
def euler_rates(phi, theta, p, q, r, out):  # type: ignore[no-untyped-def]
    """Euler-angle rates ``[φ̇ θ̇ ψ̇]`` from body rates (singular at θ = ±π/2)."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    out[0] = p + sf * tt * q + cf * tt * r
    out[1] = cf * q - sf * r
    out[2] = (sf * q + cf * r) / ct


def rotations_zyx(angles: np.ndarray) -> np.ndarray:
    """Body-to-world rotations ``Rz(ψ) Ry(θ) Rx(φ)`` for many Z-Y-X angles (N, 3) → (N, 3, 3)."""
    cf, sf = np.cos(angles[:, 0]), np.sin(angles[:, 0])
    ct, st = np.cos(angles[:, 1]), np.sin(angles[:, 1])
    cp, sp = np.cos(angles[:, 2]), np.sin(angles[:, 2])
    return np.stack([np.stack([ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp], -1),
                     np.stack([ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp], -1),
                     np.stack([-st, sf * ct, cf * ct], -1)], axis=1)
