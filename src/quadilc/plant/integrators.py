"""One control period of a plant: the generic kernel interface and the paper model's RK4.

Every plant the closed loop can fly implements three compiled functions for its kernel
bundle (:func:`quadilc._dispatch.implements`):

- :func:`plant_period` advances the plant state and its actuator state in place over one
  control period under a held command, and returns the input the rotors applied at its start;
- :func:`plant_observe` writes the paper's 12-state of the plant state (what a perfect sensor
  reads, :mod:`quadilc.plant.dynamics` conventions);
- :func:`plant_reset` sets the plant and actuator state from a 12-state and rotor forces.

For the paper model (:class:`~quadilc.plant.dynamics.PaperPlant`) the plant state is the
12-state itself and the actuator state the four rotor forces. The command is held over the
period; each rotor force follows it through an optional first-order lag, solved exactly (so
RK4 sees the rotor forces at its stage times), and each rotor is clipped to its physical
range. The disturbance is given on the grid of half plant steps, so every RK4 stage reads its
exact value.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc.plant.dynamics import PaperPlant, paper_plant, state_derivative
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.params import QuadrotorParams


def plant_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    """Advance ``x`` and ``actuator`` in place over ``n_sub`` plant steps of ``dt`` s.

    ``u_cmd`` (4,) is the commanded paper input, held; ``d_half`` (2 n_sub + 1, 6) the
    disturbance at half-step times (N, N·m); ``ceiling`` the rotors' current maximum force
    (N; a fault may lower it) and ``efficiency`` (4,) the fraction of its force each rotor
    delivers. Returns the input (4,) the rotors applied at the start of the period.
    (Dispatched on ``plant``'s type; compiled code only.)
    """
    raise NotImplementedError


def plant_observe(plant, x, out):  # type: ignore[no-untyped-def]
    """Write the 12-state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` of plant state ``x`` into ``out``."""
    raise NotImplementedError


def plant_reset(plant, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    """Set plant state ``x`` and ``actuator`` from a 12-state and rotor forces (4,), N."""
    raise NotImplementedError


@numba.njit(cache=True, inline="always")
def _mix(f, k, out):  # type: ignore[no-untyped-def]
    out[0] = f[0] + f[1] + f[2] + f[3]
    out[1] = f[3] - f[1]
    out[2] = f[2] - f[0]
    out[3] = k * (f[3] + f[1] - f[0] - f[2])


@implements(plant_period, PaperPlant)
def _paper_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    rotor = actuator
    k = plant.yaw_moment_coefficient
    tau = plant.motor_time_constant
    target = np.empty(4)
    forces_from_input(u_cmd[0], u_cmd[1], u_cmd[2], u_cmd[3], k, target)
    clip_rotor_forces(target, plant.min_rotor_thrust, ceiling)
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
        state_derivative(x, u0[0], u0[1], u0[2], u0[3], d0, plant, k1)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        state_derivative(xs, um[0], um[1], um[2], um[3], dm, plant, k2)
        for i in range(12):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        state_derivative(xs, um[0], um[1], um[2], um[3], dm, plant, k3)
        for i in range(12):
            xs[i] = x[i] + dt * k3[i]
        state_derivative(xs, ue[0], ue[1], ue[2], ue[3], de, plant, k4)
        for i in range(12):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(4):
            rotor[i] = f_end[i]
    return applied


@implements(plant_observe, PaperPlant)
def _paper_observe(plant, x, out):  # type: ignore[no-untyped-def]
    for i in range(12):
        out[i] = x[i]


@implements(plant_reset, PaperPlant)
def _paper_reset(plant, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    for i in range(12):
        x[i] = state12[i]
    for i in range(4):
        actuator[i] = forces[i]


#: Sizes of the plant and actuator state of each kernel bundle type (Python side).
STATE_SIZES: dict[type, tuple[int, int]] = {PaperPlant: (12, 4)}

#: How each plant parameter class becomes its kernel bundle (a plant module adds its own).
PLANT_KERNELS: dict[type, Callable[[Any], Any]] = {QuadrotorParams: paper_plant}


def plant_kernel(params: object) -> Any:
    """The kernel bundle of a plant's parameters."""
    try:
        return PLANT_KERNELS[type(params)](params)
    except KeyError:
        raise ValueError(f"plant: no compiled model for {type(params).__name__}") from None


@numba.njit(cache=True)
def advance(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    """:func:`plant_period` callable from Python."""
    return plant_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency)


@numba.njit(cache=True)
def observe(plant, x, out):  # type: ignore[no-untyped-def]
    """:func:`plant_observe` callable from Python."""
    plant_observe(plant, x, out)


@numba.njit(cache=True)
def reset(plant, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    """:func:`plant_reset` callable from Python."""
    plant_reset(plant, x, actuator, state12, forces)


_HEALTHY = np.ones(4)


def rk4_period(params: QuadrotorParams, state: np.ndarray, rotor: np.ndarray, u: np.ndarray,
               d_half: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One control period of the paper model as a pure function: new (state, rotor forces).

    ``state`` (12,), ``rotor`` (4,) N, ``u`` (4,) the commanded input, ``d_half``
    (2 S + 1, 6) the disturbance at half plant steps (S = plant steps in the period), ``dt``
    the plant step, s.
    """
    x = np.array(state, dtype=float)
    r = np.array(rotor, dtype=float)
    d = np.ascontiguousarray(d_half, dtype=float)
    n_sub = (d.shape[0] - 1) // 2
    advance(paper_plant(params), x, r, np.asarray(u, dtype=float), d, dt, n_sub,
            float(params.max_rotor_thrust), _HEALTHY)
    return x, r
