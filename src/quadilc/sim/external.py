"""Plants that are not compiled kernels: another simulator (RotorPy) or a vehicle's bridge.

An :class:`ExternalPlant` is flown by :func:`quadilc.sim.runner.run_trial` period by period
from Python, with the same measurement chain, sensor faults, bounds and logs as the compiled
loop (:func:`quadilc.sim.loop.sense_from`, :func:`quadilc.sim.loop.violation`). Commands
follow the plant's own interface:

- ``"moments"``: the paper's input, ``plant.advance(u, d_half, dt, n_sub)``;
- ``"rates"``: thrust and body rates to the plant's own rate loop
  (``plant.advance_ctbr(thrust, rates, ...)``, RotorPy's ``cmd_ctbr``);
- ``"attitude"``: thrust and Z-Y-X angles to its attitude loop
  (``plant.advance_ctatt(thrust, quaternion, ...)``, RotorPy's ``cmd_ctatt``).

The plant must offer ``reset(state12, t)`` (with a ``rotor_forces=`` keyword, (4,) N, if it
can start its rotors at the start's thrust as the compiled plants do), ``state12()`` and the
``advance*`` method of its command interface, each ``advance*`` returning the input (4,) the
rotors produced at the start of the period. Rotor faults and latency need a compiled plant
and are refused here.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

COMMANDS = ("moments", "rates", "attitude")


@dataclass(frozen=True, eq=False)
class ExternalPlant:
    """A Python plant and the command interface it is flown through.

    Attributes:
        plant: e.g. :class:`quadilc.plant.rotorpy_backend.RotorPyPlant`.
        command: "moments", "rates" or "attitude".
        mass, gravity: of the vehicle, kg and m/s² (for the initial state and hover thrust).
    """

    plant: Any
    command: str = "moments"
    mass: float = 0.8
    gravity: float = 9.8

    def __post_init__(self) -> None:
        if self.command not in COMMANDS:
            raise ValueError(f"command: expected one of {', '.join(COMMANDS)}, "
                             f"got {self.command!r}")

    def reset(self, state12: np.ndarray, rotor_forces: np.ndarray) -> None:
        """Place the plant at the paper 12-state ``state12`` at t = 0 with its rotors giving
        ``rotor_forces`` (4,) N, as the compiled plants start, when its ``reset`` takes them
        (``rotor_forces=``); else as its own ``reset(state12, t)`` places it."""
        if "rotor_forces" in inspect.signature(self.plant.reset).parameters:
            self.plant.reset(state12, 0.0, rotor_forces=rotor_forces)
        else:
            self.plant.reset(state12, 0.0)

    def advance(self, u: np.ndarray, d_half: np.ndarray, dt: float, n_sub: int) -> np.ndarray:
        """Fly one period under command ``u`` (4,); the applied input at its start."""
        if self.command == "moments":
            return np.asarray(self.plant.advance(u, d_half, dt, n_sub), dtype=float)
        if self.command == "rates":
            return np.asarray(self.plant.advance_ctbr(float(u[0]), u[1:4], d_half, dt, n_sub),
                              dtype=float)
        return np.asarray(self.plant.advance_ctatt(float(u[0]), _quaternion(u[1:4]), d_half,
                                                   dt, n_sub), dtype=float)


def _quaternion(angles: np.ndarray) -> np.ndarray:
    """[x y z w] of Z-Y-X Euler angles (body to world)."""
    phi, theta, psi = (0.5 * float(a) for a in angles)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([sf * ct * cp - cf * st * sp, cf * st * cp + sf * ct * sp,
                     cf * ct * sp - sf * st * cp, cf * ct * cp + sf * st * sp])
