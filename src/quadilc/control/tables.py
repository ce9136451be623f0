"""The reference on the control grid, tabulated once per controller and trial length."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference


class ReferenceTables(NamedTuple):
    """The reference at control instants ``k T``, k = 0..K−1 (K covers the trial plus the
    controllers' look-ahead), as compiled controllers read it.

    Attributes:
        position, velocity, acceleration: (K, 3), m, m/s, m/s², world frame.
        attitude: (K, 9), the reference's nominal attitude by exact inversion of its
            acceleration (no disturbance) with its derivatives: [φ θ ψ, φ̇ θ̇ ψ̇, φ̈ θ̈ ψ̈]
            (rad, rad/s, rad/s²; ψ is the reference's yaw).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    attitude: np.ndarray


def tabulate(reference: Reference, model: QuadrotorParams, control_period: float,
             rows: int) -> ReferenceTables:
    """``rows`` instants of ``reference`` on the grid of ``control_period`` s."""
    t = np.arange(rows) * control_period
    ref = reference.evaluate(t)
    return ReferenceTables(np.ascontiguousarray(ref.position),
                           np.ascontiguousarray(ref.velocity),
                           np.ascontiguousarray(ref.acceleration),
                           nominal_attitude(reference, t, model))


def nominal_attitude(reference: Reference, times: np.ndarray, model: QuadrotorParams
                     ) -> np.ndarray:
    """The reference's attitude by exact inversion (no disturbance), with its derivatives.

    Returns (len(times), 9): [φ θ ψ, φ̇ θ̇ ψ̇, φ̈ θ̈ ψ̈] (rad, rad/s, rad/s²); roll and pitch
    rates by central differences of the inversion (step 1e-4 s).
    """
    h = 1e-4
    angles = []
    for shift in (-h, 0.0, h):
        ref = reference.evaluate(times + shift)
        _, phi, theta = thrust_and_attitude(ref.acceleration, ref.yaw, model.mass, model.gravity)
        angles.append(np.stack([phi, theta], axis=1))
    lo, mid, hi = angles
    ref = reference.evaluate(times)
    out = np.empty((len(times), 9))
    out[:, 0:2] = mid
    out[:, 2] = ref.yaw
    out[:, 3:5] = (hi - lo) / (2 * h)
    out[:, 5] = ref.yaw_rate
    out[:, 6:8] = (hi - 2 * mid + lo) / (h * h)
    out[:, 8] = ref.yaw_acceleration
    return out
