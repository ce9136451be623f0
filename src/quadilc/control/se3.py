"""Geometric tracking on SE(3) (Lee, Leok & McClamroch 2010), the baseline RotorPy users know.

Position and velocity errors give a desired force ``F = m (−k_x e_x − k_v e_v + ẍ_d + f_ff
+ g e₃)`` (world frame); the thrust is its projection on the body axis, ``u1 = F·R e₃``; the
desired attitude ``R_d = [b₂ × b₃, b₂, b₃]`` has ``b₃ = F/‖F‖`` and ``b₂ ∝ b₃ × [cos ψ_d,
sin ψ_d, 0]``; the attitude error ``e_R = ½ (R_dᵀR − RᵀR_d)^∨`` and rate error
``e_Ω = Ω − RᵀR_d Ω_d`` give the moment ``M = J(−k_R e_R − k_Ω e_Ω) + Ω × JΩ``, then the
paper's input ``[u1, M₁/l, M₂/l, M₃]`` and the same priority allocation as the cascade.

Body rates Ω come from the measured Euler-angle rates (docs/conventions.md). The commanded
acceleration and the angular acceleration are bounded like the cascade's (by the actuators
a scenario gives, :func:`~quadilc.control.controllers.command_limits`), so the two families
are compared with the same authority. ``f_ff`` (3,) m/s² is the learned feedforward of
``se3-ilc``. This module and its registry entries are all it took to add the law: the
closed loop, the learning layer, batches and the analysis use it through the contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from quadilc._dispatch import implements
from quadilc._validate import positive
from quadilc.control.base import FLAG_BAD_MEASUREMENT, FLAG_SATURATED, controller_step
from quadilc.control.controllers import CascadeSettings, CompiledLaw, command_limits
from quadilc.control.loop_laws import PIDGains
from quadilc.control.tables import ReferenceTables
from quadilc.plant.mixer import allocate_with_priority
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rotations import body_rates, rotation_zyx

S_STARTED = 0
S_LAST = 1  # last finite measurement (12)
STATE_SIZE = S_LAST + 12


@dataclass(frozen=True)
class SE3Settings:
    """Gains of the geometric controller, per unit mass and per unit inertia.

    Attributes:
        kx, kv: position and velocity gains, 1/s² and 1/s (k_x/m, k_v/m of the paper).
        kr, kw: attitude and rate gains, 1/s² and 1/s (J⁻¹k_R, J⁻¹k_Ω per axis).
        max_tilt: bound used for the acceleration limits (as the cascade's), rad.
    """

    kx: float = 2.5
    kv: float = 1.6
    kr: float = 36.0
    kw: float = 8.3
    max_tilt: float = 0.6

    def __post_init__(self) -> None:
        for name in ("kx", "kv", "kr", "kw", "max_tilt"):
            positive(name, getattr(self, name))

    def lookahead(self, control_period: float) -> int:
        return 1

    def build(self, model: QuadrotorParams, tables: ReferenceTables,
              control_period: float) -> CompiledLaw:
        # the cascade's limits with the same tilt: the same authority for both families
        same = CascadeSettings(position=PIDGains(kp=1.0, kd=0.0),
                               attitude=PIDGains(kp=1.0, kd=0.0), max_tilt=self.max_tilt)
        pos_lim, att_lim = command_limits(model, same)
        bundle = SE3Data(self.kx, self.kv, self.kr, self.kw, float(model.mass),
                         float(model.gravity), float(model.Ix), float(model.Iy),
                         float(model.Iz), float(model.arm_length),
                         float(model.yaw_moment_coefficient), float(model.min_rotor_thrust),
                         float(model.max_rotor_thrust), pos_lim, att_lim, tables)
        return CompiledLaw(bundle, STATE_SIZE, np.zeros(0, dtype=np.int64), 3)


class SE3Data(NamedTuple):
    """Kernel bundle of :class:`SE3Settings` (gains, the model, limits, reference)."""

    kx: float
    kv: float
    kr: float
    kw: float
    mass: float
    gravity: float
    Ix: float
    Iy: float
    Iz: float
    arm_length: float
    yaw_moment_coefficient: float
    min_rotor_thrust: float
    max_rotor_thrust: float
    position_limits: np.ndarray
    attitude_limits: np.ndarray
    tables: ReferenceTables


@implements(controller_step, SE3Data)
def se3_step(c, k, meas, cs, ff, u_out):  # type: ignore[no-untyped-def]
    """One period of the geometric controller (``controller_step`` for :class:`SE3Data`)."""
    flags = 0
    x = cs[S_LAST:S_LAST + 12]
    finite = True
    for i in range(12):
        if not math.isfinite(meas[i]):
            finite = False
    if finite:
        for i in range(12):
            x[i] = meas[i]
    else:
        flags |= FLAG_BAD_MEASUREMENT
        if cs[S_STARTED] == 0.0:
            u_out[0] = c.mass * c.gravity
            u_out[1] = 0.0
            u_out[2] = 0.0
            u_out[3] = 0.0
            return flags
    tb = c.tables
    pl, al = c.position_limits, c.attitude_limits
    # desired force per unit mass, world frame
    acc = np.empty(3)
    for i in range(3):
        a = (-c.kx * (x[i] - tb.position[k, i]) - c.kv * (x[6 + i] - tb.velocity[k, i])
             + tb.acceleration[k, i] + ff[i])
        acc[i] = min(pl[i, 1], max(pl[i, 0], a))
    acc[2] += c.gravity
    r = np.empty((3, 3))
    rotation_zyx(x[3], x[4], x[5], r)
    norm = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
    thrust = c.mass * (acc[0] * r[0, 2] + acc[1] * r[1, 2] + acc[2] * r[2, 2])
    b3 = acc / norm
    psi_d = tb.attitude[k, 2]
    c1 = np.array([math.cos(psi_d), math.sin(psi_d), 0.0])
    b2 = np.cross(b3, c1)
    b2 /= math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])
    b1 = np.cross(b2, b3)
    rd = np.empty((3, 3))
    for i in range(3):
        rd[i, 0], rd[i, 1], rd[i, 2] = b1[i], b2[i], b3[i]
    e = rd.T @ r - r.T @ rd
    e_r = 0.5 * np.array([e[2, 1], e[0, 2], e[1, 0]])
    omega = np.empty(3)
    body_rates(x[3], x[4], x[9:12], omega)
    # desired body rates: the reference's nominal attitude motion in the desired frame
    omega_d = np.empty(3)
    body_rates(tb.attitude[k, 0], tb.attitude[k, 1], tb.attitude[k, 3:6], omega_d)
    rel = r.T @ rd
    inertia = np.array([c.Ix, c.Iy, c.Iz])
    moment = np.empty(3)
    for i in range(3):
        w_d = rel[i, 0] * omega_d[0] + rel[i, 1] * omega_d[1] + rel[i, 2] * omega_d[2]
        alpha = -c.kr * e_r[i] - c.kw * (omega[i] - w_d)
        alpha = min(al[i, 1], max(al[i, 0], alpha))
        moment[i] = inertia[i] * alpha
    jw = inertia * omega
    moment += np.cross(omega, jw)
    u = np.empty(4)
    u[0] = thrust
    u[1] = moment[0] / c.arm_length
    u[2] = moment[1] / c.arm_length
    u[3] = moment[2]
    if not allocate_with_priority(u, c.yaw_moment_coefficient, c.min_rotor_thrust,
                                  c.max_rotor_thrust, u_out):
        flags |= FLAG_SATURATED
    cs[S_STARTED] = 1.0
    return flags
