"""What a controller's command means: the plant's own inputs, or setpoints for an autopilot.

Real flight stacks take thrust plus body-rate or attitude setpoints (PX4 offboard, the
Crazyflie commander, RotorPy's ``cmd_ctbr`` / ``cmd_ctatt``) and close their own inner loop
at a higher rate. A scenario places one of these between the controller and the plant; the
closed loop (:mod:`quadilc.sim.loop`) hands each command to :func:`drive`, dispatched on the
autopilot bundle's type:

- :class:`DirectInput` (no autopilot): the command is the paper's input ``[u1 u2 u3 u4]``;
- :class:`RateAutopilot`: the command is ``[thrust N, p, q, r rad/s]`` (body rates); a rate
  PID per axis gives angular accelerations, moments ``M = J α``, the priority allocation
  and the rotor limits;
- :class:`AttitudeAutopilot`: the command is ``[thrust N, φ, θ, ψ rad]``; a proportional
  attitude loop on the body-frame attitude error gives body-rate setpoints (bounded), then the
  rate PID as above.

The autopilot runs every ``every`` plant steps on the true state (a flight controller's own
high-rate IMU), with its integrators in the loop state. Its gains are the vehicle's, not the
controller's: the learning layer does not know them and identifies the inner loop's response
from the flown data instead (:mod:`quadilc.learning.inner_loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc._validate import positive
from quadilc.plant.integrators import plant_observe, plant_period
from quadilc.plant.mixer import allocate_with_priority
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rotations import body_rates, rotation_zyx


def drive(ap, plant, st, u, d, dt, n, ceiling, efficiency):  # type: ignore[no-untyped-def]
    """Fly ``n`` plant steps with the command ``u`` acting; the input the rotors applied at
    the start. Dispatched on ``ap``'s type; compiled code only."""
    raise NotImplementedError


class DirectInput(NamedTuple):
    """No autopilot: the command is the paper's input."""


@implements(drive, DirectInput)
def _direct(ap, plant, st, u, d, dt, n, ceiling, efficiency):  # type: ignore[no-untyped-def]
    return plant_period(plant, st.plant, st.actuator, u, d, dt, n, ceiling, efficiency)


@dataclass(frozen=True)
class AutopilotSettings:
    """A flight controller's inner loops, as common autopilots run them.

    Attributes:
        mode: "rates" (setpoints: thrust and body rates) or "attitude" (thrust and Z-Y-X
            Euler angles).
        rate_gain, rate_integral, rate_damping: the rate PID per axis, on the body-rate
            error: α = J⁻¹M = kp e + ki ∫e − kd ω̇ (1/s, 1/s², dimensionless).
        attitude_gain: the attitude loop's proportional gain, 1/s (attitude mode).
        max_rate: bound on the body-rate setpoints, rad/s.
        rate_hz: how often the autopilot runs, Hz (a divisor of the plant rate).
    """

    mode: str = "rates"
    rate_gain: float = 12.0
    rate_integral: float = 10.0
    rate_damping: float = 0.0
    attitude_gain: float = 5.0
    max_rate: float = 3.0
    rate_hz: float = 500.0

    def __post_init__(self) -> None:
        if self.mode not in ("rates", "attitude"):
            raise ValueError(f"mode: expected 'rates' or 'attitude', got {self.mode!r}")
        for name in ("rate_gain", "attitude_gain", "max_rate", "rate_hz"):
            positive(name, getattr(self, name))
        for name in ("rate_integral", "rate_damping"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")

    def bundle(self, params: QuadrotorParams, plant_dt: float) -> RateAutopilot | AttitudeAutopilot:
        every = int(round(1.0 / (self.rate_hz * plant_dt)))
        if every < 1 or abs(every * plant_dt * self.rate_hz - 1.0) > 1e-9:
            raise ValueError(f"rate_hz: {self.rate_hz} Hz does not divide the plant rate "
                             f"{1.0 / plant_dt:g} Hz")
        rates = RateAutopilot(self.rate_gain, self.rate_integral, self.rate_damping, every,
                              every * plant_dt, float(params.Ix), float(params.Iy),
                              float(params.Iz), float(params.arm_length),
                              float(params.yaw_moment_coefficient),
                              float(params.min_rotor_thrust), float(params.max_rotor_thrust))
        if self.mode == "rates":
            return rates
        return AttitudeAutopilot(rates, self.attitude_gain, self.max_rate)


class RateAutopilot(NamedTuple):
    """Kernel bundle of the rate loop (see :class:`AutopilotSettings`)."""

    kp: float
    ki: float
    kd: float
    every: int  # plant steps per autopilot step
    dt: float  # s
    Ix: float
    Iy: float
    Iz: float
    arm_length: float
    yaw_moment_coefficient: float
    min_rotor_thrust: float
    max_rotor_thrust: float


class AttitudeAutopilot(NamedTuple):
    """Kernel bundle of the attitude loop around a :class:`RateAutopilot`."""

    rates: RateAutopilot
    kp: float
    max_rate: float


#: Autopilot state: integrators (3), last body rates (3), started (1).
AUTOPILOT_STATE = 7


@numba.njit(cache=True)
def _rate_loop(r, thrust, rate_sp, x, s, u_out):  # type: ignore[no-untyped-def]
    """The rate PID: the paper's input for the body-rate setpoint ``rate_sp`` (3,)."""
    w = np.empty(3)
    body_rates(x[3], x[4], x[9:12], w)
    if s[6] == 0.0:
        for i in range(3):
            s[3 + i] = w[i]
        s[6] = 1.0
    inertia = (r.Ix, r.Iy, r.Iz)
    m = np.empty(3)
    for i in range(3):
        e = rate_sp[i] - w[i]
        # anti-windup: the integrator holds at most a rad of accumulated rate error
        s[i] = min(1.0, max(-1.0, s[i] + e * r.dt))
        dw = (w[i] - s[3 + i]) / r.dt
        s[3 + i] = w[i]
        m[i] = inertia[i] * (r.kp * e + r.ki * s[i] - r.kd * dw)
    u = np.empty(4)
    u[0] = thrust
    u[1] = m[0] / r.arm_length
    u[2] = m[1] / r.arm_length
    u[3] = m[2]
    allocate_with_priority(u, r.yaw_moment_coefficient, r.min_rotor_thrust,
                           r.max_rotor_thrust, u_out)


@numba.njit(cache=True)
def _fly_ticks(r, ap, plant, st, u, d, dt, n, ceiling, efficiency):  # type: ignore[no-untyped-def]
    applied = np.empty(4)
    x12 = np.empty(12)
    cmd = np.empty(4)
    rate_sp = np.empty(3)
    i = 0
    while i < n:
        m = min(r.every, n - i)
        plant_observe(plant, st.plant, x12)
        _setpoint(ap, u, x12, rate_sp)
        _rate_loop(r, u[0], rate_sp, x12, st.autopilot, cmd)
        a = plant_period(plant, st.plant, st.actuator, cmd, d[2 * i: 2 * (i + m) + 1], dt, m,
                         ceiling, efficiency)
        if i == 0:
            for j in range(4):
                applied[j] = a[j]
        i += m
    return applied


def _setpoint(ap, u, x12, rate_sp):  # type: ignore[no-untyped-def]
    """The body-rate setpoint (3,) of command ``u``. Dispatched on ``ap``'s type."""
    raise NotImplementedError


@implements(_setpoint, RateAutopilot)
def _rates_setpoint(ap, u, x12, rate_sp):  # type: ignore[no-untyped-def]
    for i in range(3):
        rate_sp[i] = u[1 + i]


@implements(_setpoint, AttitudeAutopilot)
def _attitude_setpoint(ap, u, x12, rate_sp):  # type: ignore[no-untyped-def]
    # body-frame attitude error e = ½ (R_dᵀR − RᵀR_d)^∨ (as geometric controllers and
    # flight stacks use), rate setpoint −kp e, bounded
    r = np.empty((3, 3))
    rd = np.empty((3, 3))
    rotation_zyx(x12[3], x12[4], x12[5], r)
    rotation_zyx(u[1], u[2], u[3], rd)
    e = rd.T @ r - r.T @ rd
    err = (0.5 * e[2, 1], 0.5 * e[0, 2], 0.5 * e[1, 0])
    for i in range(3):
        rate_sp[i] = min(ap.max_rate, max(-ap.max_rate, -ap.kp * err[i]))


@implements(drive, RateAutopilot)
def _drive_rates(ap, plant, st, u, d, dt, n, ceiling, efficiency):  # type: ignore[no-untyped-def]
    return _fly_ticks(ap, ap, plant, st, u, d, dt, n, ceiling, efficiency)


@implements(drive, AttitudeAutopilot)
def _drive_attitude(ap, plant, st, u, d, dt, n, ceiling, efficiency):  # type: ignore[no-untyped-def]
    return _fly_ticks(ap.rates, ap, plant, st, u, d, dt, n, ceiling, efficiency)
