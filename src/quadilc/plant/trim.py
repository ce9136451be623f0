"""The aerodynamic force a vehicle flies in at the start of a trial on the reference.

A trial that starts on the reference is a vehicle already flying it: its position, velocity
and the attitude and thrust that give the reference's acceleration. On a plant with
aerodynamics (the rigid-body plant, RotorPy) that attitude is not the drag-free inversion's:
at the lemniscate's 3.8 m/s start the paper vehicle's rotor drag alone decelerates it by
about 1.8 m/s², so a vehicle in steady flight there is pitched about 0.18 rad further into
the wind than the drag-free inversion says. Started drag-free, the vehicle begins every
trial with a deceleration no controller can take out in time (its pitch authority is
saturated from the first period), a transient that repeats and that learning cannot remove:
it dominated what ``mpc-ilc`` left on RotorPy (39 mm RMS in the first second against 2 mm
after it).

:func:`start_force` is that force, read from the plant's own derivative (rotor drag, induced
inflow, translational lift, frame drag, whatever the description models), in the form of the
paper's disturbance force (world frame, N, the plant feels ``−d``), at the instants the trim
start is differenced at. :func:`quadilc.sim.runner.initial_state` starts in its trim.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.rigid_body import (
    VELOCITY,
    RigidBodyParams,
    RigidBodyQuadrotor,
    paper_state_to_rigid,
)
from quadilc.plant.rotations import rotations_zyx
from quadilc.references.base import Reference

#: Fixed-point passes of force → attitude → force (the force depends on the attitude only
#: through the body-frame airspeed: each pass shrinks the error by the tilt change's share of
#: the force, ~0.2 at 3.8 m/s; four passes leave < 1e-3 of it).
PASSES = 6


def aerodynamic_description(params: Any) -> RigidBodyParams | None:
    """The rigid-body description of a flown plant that has aerodynamics, else None.

    ``params`` is a scenario's plant: :class:`RigidBodyParams`, or an external plant whose
    ``plant.params`` is one (RotorPy's, which integrates the same aerodynamics; docs/plants.md).
    """
    rb = params if isinstance(params, RigidBodyParams) else getattr(
        getattr(params, "plant", None), "params", None)
    if not isinstance(rb, RigidBodyParams) or not getattr(getattr(params, "plant", None),
                                                           "aero", True):
        return None
    aero = (rb.rotor_drag_coefficient, rb.induced_inflow_coefficient,
            rb.translational_lift_coefficient, *rb.parasitic_drag)
    return rb if any(aero) else None


def start_force(params: Any, reference: Reference, times: np.ndarray,
                force: np.ndarray | None = None) -> np.ndarray | None:
    """The aerodynamic force on the vehicle in trim on ``reference`` at ``times`` (K,) s.

    Args:
        params: the flown plant (see :func:`aerodynamic_description`).
        reference: desired position and yaw.
        times: instants (K,), s.
        force: a disturbance force (K, 3), N, world, already acting (the trim start's), or
            None.

    Returns:
        (K, 3) world-frame force, N, as the paper's disturbance ``d_F`` (the plant feels
        ``−d_F``), plus ``force``; None for a plant without aerodynamics (then the start is
        the drag-free inversion's). The body rates are taken as zero and the four rotors as
        equal: the force's share from ``ω × r`` at the hubs and from the moments' rotor
        split is left to the feedback.
    """
    rb = aerodynamic_description(params)
    if rb is None:
        return None
    t = np.asarray(times, dtype=float).reshape(-1)
    s = reference.evaluate(t)
    base = np.zeros((t.size, 3)) if force is None else np.asarray(force, dtype=float)
    quad = RigidBodyQuadrotor(rb)
    m, g = rb.mass, rb.gravity
    yaw = np.broadcast_to(np.asarray(s.yaw, dtype=float), t.shape)
    d = base.copy()
    for _ in range(PASSES):
        thrust, phi, theta = thrust_and_attitude(s.acceleration, yaw, m, g, d)
        rot = rotations_zyx(np.stack([phi, theta, yaw], axis=1))
        aero = np.empty((t.size, 3))
        for k in range(t.size):
            x12 = np.zeros(12)
            x12[3:6] = phi[k], theta[k], yaw[k]
            x12[6:9] = s.velocity[k]
            speed = np.full(4, np.sqrt(0.25 * thrust[k] / rb.thrust_coefficient))
            x = paper_state_to_rigid(x12, speed)
            acc = quad.derivatives(x, speed)[VELOCITY]
            # what the plant adds to the rotor thrust along body z and gravity
            aero[k] = acc - rot[k, :, 2] * (4.0 * rb.thrust_coefficient * speed[0] ** 2 / m)
            aero[k, 2] += g
        d = base - m * aero
    return d
