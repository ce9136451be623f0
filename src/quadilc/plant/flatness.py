"""Exact inversion of the paper's force equations (differential flatness in position and yaw)."""

from __future__ import annotations

import numpy as np


def thrust_and_attitude(acceleration: np.ndarray, yaw: np.ndarray | float, mass: float,
                        gravity: float, force_disturbance: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thrust u1 (N) and roll, pitch (rad) that produce ``acceleration`` at heading ``yaw``.

    Inverts ``m a = R(φ,θ,ψ) e_z u1 − m g e_z − d`` for (u1, φ, θ) given ψ:
    ``φ = asin(n_x sinψ − n_y cosψ)``, ``θ = atan2(n_x cosψ + n_y sinψ, n_z)`` with
    ``n = (m a + m g e_z + d) / u1`` the thrust direction. Shapes: acceleration (..., 3) m/s²,
    yaw (...) rad, force_disturbance (..., 3) N; returns arrays of shape (...).
    """
    a = np.asarray(acceleration, dtype=float)
    force = mass * a
    force[..., 2] += mass * gravity
    if force_disturbance is not None:
        force = force + np.asarray(force_disturbance, dtype=float)
    thrust = np.linalg.norm(force, axis=-1)
    n = force / np.maximum(thrust, 1e-12)[..., None]
    s, c = np.sin(yaw), np.cos(yaw)
    phi = np.arcsin(np.clip(n[..., 0] * s - n[..., 1] * c, -1.0, 1.0))
    theta = np.arctan2(n[..., 0] * c + n[..., 1] * s, n[..., 2])
    return thrust, phi, theta
