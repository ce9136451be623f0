"""Fixed-step RK4 of the plant over one control period, zero-order hold on the command.

The command is held over the period; each rotor force follows it through an optional
first-order lag, solved exactly (so RK4 sees the rotor forces at its stage times), and each
rotor is clipped to its physical range. The disturbance is given on the grid of half plant
steps, so every RK4 stage reads its exact value.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from quadilc.plant.dynamics import state_derivative
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.params import QuadrotorParams


class ActuatorModel:
    """Rotor limits and lag of a :class:`QuadrotorParams` as the kernels read them."""

    def __init__(self, params: QuadrotorParams):
        self.params_array = params.as_array()
        self.f_min = float(params.min_rotor_thrust)
        self.f_max = float(params.max_rotor_thrust)
        self.tau = float(params.motor_time_constant)


@numba.njit(cache=True, inline="always")
def _mix(f, k, out):  # type: ignore[no-untyped-def]
    out[0] = f[0] + f[1] + f[2] + f[3]
    out[1] = f[3] - f[1]
    out[2] = f[2] - f[0]
    out[3] = k * (f[3] + f[1] - f[0] - f[2])


_HEALTHY = np.ones(4)


@numba.njit(cache=True)
def advance_period(x, rotor, u_cmd, d_half, dt, n_sub, p, f_min, f_max, tau):  # type: ignore[no-untyped-def]
    """Advance state ``x`` (12,) and rotor forces ``rotor`` (4,) in place over ``n_sub`` steps.

    ``u_cmd`` (4,) is the commanded input, ``d_half`` (2 n_sub + 1, 6) the disturbance at
    half-step times, ``dt`` the plant step (s). Returns the input the rotors actually applied
    at the start of the period (4,), after clipping.
    """
    return advance_period_with(x, rotor, u_cmd, d_half, dt, n_sub, p, f_min, f_max, tau,
                               _HEALTHY)


@numba.njit(cache=True)
def advance_period_with(x, rotor, u_cmd, d_half, dt, n_sub, p, f_min, f_max, tau,  # type: ignore[no-untyped-def]
                        efficiency):
    """:func:`advance_period` with each rotor producing ``efficiency[i]`` (4,) of its force.

    A damaged rotor (efficiency < 1) is a fault the controller does not know about.
    """
    k = p[6]
    target = np.empty(4)
    forces_from_input(u_cmd[0], u_cmd[1], u_cmd[2], u_cmd[3], k, target)
    clip_rotor_forces(target, f_min, f_max)
    for i in range(4):
        target[i] *= efficiency[i]
    if tau <= 0.0:
        for i in range(4):
            rotor[i] = target[i]
    applied = np.empty(4)
    _mix(rotor, k, applied)
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xs = np.empty(12)
    f_mid = np.empty(4)
    f_end = np.empty(4)
    u0 = np.empty(4)
    um = np.empty(4)
    ue = np.empty(4)
    a_half = math.exp(-0.5 * dt / tau) if tau > 0.0 else 0.0
    for s in range(n_sub):
        for i in range(4):
            f_mid[i] = target[i] + (rotor[i] - target[i]) * a_half
            f_end[i] = target[i] + (f_mid[i] - target[i]) * a_half
        _mix(rotor, k, u0)
        _mix(f_mid, k, um)
        _mix(f_end, k, ue)
        d0 = d_half[2 * s]
        dm = d_half[2 * s + 1]
        de = d_half[2 * s + 2]
        state_derivative(x, u0[0], u0[1], u0[2], u0[3], d0, p, k1)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        state_derivative(xs, um[0], um[1], um[2], um[3], dm, p, k2)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        state_derivative(xs, um[0], um[1], um[2], um[3], dm, p, k3)
        for i in range(12):
            xs[i] = x[i] + dt * k3[i]
        state_derivative(xs, ue[0], ue[1], ue[2], ue[3], de, p, k4)
        for i in range(12):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(4):
            rotor[i] = f_end[i]
    return applied


def rk4_period(params: QuadrotorParams, state: np.ndarray, rotor: np.ndarray, u: np.ndarray,
               d_half: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Pure-function form of :func:`advance_period`: returns new (state, rotor forces)."""
    act = ActuatorModel(params)
    x = np.array(state, dtype=float)
    r = np.array(rotor, dtype=float)
    d = np.ascontiguousarray(d_half, dtype=float)
    n_sub = (d.shape[0] - 1) // 2
    advance_period(x, r, np.asarray(u, dtype=float), d, dt, n_sub, act.params_array,
                   act.f_min, act.f_max, act.tau)
    return x, r
