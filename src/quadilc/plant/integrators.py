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
from quadilc.plant.dynamics import PaperPlant, derivative, paper_plant
from quadilc.plant.mixer import input_forces
from quadilc.plant.params import QuadrotorParams


def plant_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    """Advance ``x`` and ``actuator`` in place over ``n_sub`` plant steps of ``dt`` s.

    ``u_cmd`` (4,) is the commanded paper input, held; ``d_half`` (2 n_sub + 1, 6) the
    disturbance at half-step times (N, N·m); ``ceiling`` the rotors' current maximum force
    (N; a fault may lower it) and ``efficiency`` (4,) the fraction of its force each rotor
    delivers. Returns the input the rotors applied at the start of the period: (4,), an
    array or a 4-tuple (the paper model's, which allocates nothing).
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
def _mixed(f0, f1, f2, f3, k):  # type: ignore[no-untyped-def]
    """The paper input (u1 N, u2 N, u3 N, u4 N·m) of rotor forces f0..f3 (N), a 4-tuple."""
    return (f0 + f1 + f2 + f3, f3 - f1, f2 - f0, k * (f3 + f1 - f0 - f2))


@numba.njit(cache=True, inline="always")
def _mix(f, k, out):  # type: ignore[no-untyped-def]
    u = _mixed(f[0], f[1], f[2], f[3], k)
    for i in range(4):
        out[i] = u[i]


@numba.njit(cache=True, inline="always")
def _stage(x, h, dx):  # type: ignore[no-untyped-def]
    """``x + h dx`` for 12-tuples (an RK4 stage's state)."""
    return (x[0] + h * dx[0], x[1] + h * dx[1], x[2] + h * dx[2], x[3] + h * dx[3],
            x[4] + h * dx[4], x[5] + h * dx[5], x[6] + h * dx[6], x[7] + h * dx[7],
            x[8] + h * dx[8], x[9] + h * dx[9], x[10] + h * dx[10], x[11] + h * dx[11])


@numba.njit(cache=True, inline="always")
def _rk4_step(x, dt, u0, um, ue, d0, dm, de, plant):  # type: ignore[no-untyped-def]
    """One classical RK4 step of the paper model from the 12-tuple ``x``: the input (4-tuples)
    and disturbance ((6,) rows) at the step's start, middle and end. Returns the new state."""
    k1 = derivative(x, u0[0], u0[1], u0[2], u0[3], d0, plant)
    k2 = derivative(_stage(x, 0.5 * dt, k1), um[0], um[1], um[2], um[3], dm, plant)
    k3 = derivative(_stage(x, 0.5 * dt, k2), um[0], um[1], um[2], um[3], dm, plant)
    k4 = derivative(_stage(x, dt, k3), ue[0], ue[1], ue[2], ue[3], de, plant)
    h = dt / 6.0
    return (x[0] + h * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + h * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x[2] + h * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x[3] + h * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x[4] + h * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            x[5] + h * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            x[6] + h * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
            x[7] + h * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
            x[8] + h * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
            x[9] + h * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
            x[10] + h * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
            x[11] + h * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]))


# Compiled without reference counting: the period allocates nothing (the targets, the rotor
# forces and the state live in registers), and every array it reads would otherwise cost an
# atomic increment and decrement per call.
@implements(plant_period, PaperPlant, nrt=False)
def _paper_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    rotor = actuator
    k = plant.yaw_moment_coefficient
    tau = plant.motor_time_constant
    lo = plant.min_rotor_thrust
    # the rotor targets (forces_from_input, clip_rotor_forces, the efficiency) in registers
    f = input_forces(u_cmd[0], u_cmd[1], u_cmd[2], u_cmd[3], k)
    t0 = min(max(f[0], lo), ceiling) * efficiency[0]
    t1 = min(max(f[1], lo), ceiling) * efficiency[1]
    t2 = min(max(f[2], lo), ceiling) * efficiency[2]
    t3 = min(max(f[3], lo), ceiling) * efficiency[3]
    if tau <= 0.0:
        rotor[0], rotor[1], rotor[2], rotor[3] = t0, t1, t2, t3
    r0, r1, r2, r3 = rotor[0], rotor[1], rotor[2], rotor[3]
    applied = _mixed(r0, r1, r2, r3, k)
    a_half = math.exp(-0.5 * dt / tau) if tau > 0.0 else 0.0
    # the state and rotor forces live in registers over the period (tuples, no allocation);
    # the arithmetic is the array version's, operation for operation
    xt = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])
    for s in range(n_sub):
        m0 = t0 + (r0 - t0) * a_half
        m1 = t1 + (r1 - t1) * a_half
        m2 = t2 + (r2 - t2) * a_half
        m3 = t3 + (r3 - t3) * a_half
        e0 = t0 + (m0 - t0) * a_half
        e1 = t1 + (m1 - t1) * a_half
        e2 = t2 + (m2 - t2) * a_half
        e3 = t3 + (m3 - t3) * a_half
        xt = _rk4_step(xt, dt, _mixed(r0, r1, r2, r3, k), _mixed(m0, m1, m2, m3, k),
                       _mixed(e0, e1, e2, e3, k), d_half[2 * s], d_half[2 * s + 1],
                       d_half[2 * s + 2], plant)
        r0, r1, r2, r3 = e0, e1, e2, e3
    for i in range(12):
        x[i] = xt[i]
    rotor[0], rotor[1], rotor[2], rotor[3] = r0, r1, r2, r3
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
