"""The strongest version of a disturbance the vehicle can physically reject along a flight.

The paper's D(t) = 10 + 20 sin(2πt) on every channel needs negative thrust on the paper's
0.8 kg vehicle (docs/paper-fidelity.md). This module finds, by bisection, the largest gain
on the force channels (one gain for x, y, z) and then on the roll/pitch and yaw torque
channels, such that the exact inverse dynamics of the flight (the thrust and attitude that
cancel the disturbance while following the reference, and the moments to rotate that fast)
keep every rotor force inside ``[margin, 1 − margin] · F_max``: the rest is left to the
controller.
"""

from __future__ import annotations

import numpy as np

from quadilc.disturbances import PaperDisturbance
from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.mixer import rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference


def required_rotor_forces(params: QuadrotorParams, reference: Reference, gains: np.ndarray,
                          duration: float, dt: float = 0.005,
                          shape: PaperDisturbance | None = None) -> np.ndarray:
    """Rotor forces (K, 4), N, that fly ``reference`` exactly under the scaled disturbance."""
    base = shape if shape is not None else PaperDisturbance()
    dist = PaperDisturbance(gains=tuple(np.asarray(gains, dtype=float) * np.asarray(base.gains)),
                            offset=base.offset, amplitude=base.amplitude,
                            frequency=base.frequency)
    t = np.arange(0.0, duration + dt / 2, dt)
    ref = reference.evaluate(t)
    d = dist.realize(t)
    thrust, phi, theta = thrust_and_attitude(ref.acceleration, ref.yaw, params.mass,
                                             params.gravity, d[:, :3])
    angles = np.stack([phi, theta, ref.yaw], axis=1)
    rates = np.gradient(angles, dt, axis=0)
    acc = np.gradient(rates, dt, axis=0)
    ix, iy, iz, arm = params.Ix, params.Iy, params.Iz, params.arm_length
    p, q, r = rates[:, 0], rates[:, 1], rates[:, 2]
    u = np.empty((len(t), 4))
    u[:, 0] = thrust
    u[:, 1] = (ix * acc[:, 0] - (iy - iz) * q * r + d[:, 3]) / arm
    u[:, 2] = (iy * acc[:, 1] - (iz - ix) * p * r + d[:, 4]) / arm
    u[:, 3] = iz * acc[:, 2] - (ix - iy) * q * p + d[:, 5]
    return rotor_forces(u, params)


def feasible_gains(params: QuadrotorParams, reference: Reference, duration: float,
                   margin: float = 0.15, force_margin: float = 0.25,
                   shape: PaperDisturbance | None = None) -> np.ndarray:
    """Largest per-channel gains (6,) [force x3 shared, roll/pitch shared, yaw].

    The force channels are sized first with the wider ``force_margin`` (so the torques
    keep some authority), then roll/pitch and yaw within ``margin``.

    Raises ValueError if the vehicle has no rotor limits (every gain would be feasible) or
    cannot fly the reference even without disturbance.
    """
    if not params.has_rotor_limits:
        raise ValueError("params: the vehicle has no rotor limits; every gain is feasible")
    f_max = params.max_rotor_thrust

    def ok(g: np.ndarray, m: float) -> bool:
        f = required_rotor_forces(params, reference, g, duration, shape=shape)
        return bool(np.all(np.isfinite(f)) and f.min() >= m * f_max
                    and f.max() <= (1 - m) * f_max)

    gains = np.zeros(6)
    if not ok(gains, force_margin):
        raise ValueError("reference: the vehicle cannot fly it within the rotor margin "
                         "even without disturbance")
    for channels, m in (([0, 1, 2], force_margin), ([3, 4], margin), ([5], margin)):
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            trial = gains.copy()
            trial[channels] = mid
            lo, hi = (mid, hi) if ok(trial, m) else (lo, mid)
        gains[channels] = lo
    return gains
