"""Physical parameters of the quadrotor (the paper's values and feasible variants)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from quadilc._validate import finite, nonnegative, positive


@dataclass(frozen=True)
class QuadrotorParams:
    """Parameters of the paper's Newton–Euler quadrotor model.

    Attributes:
        mass: m, kg.
        arm_length: l, m (rotor to centre).
        Ix, Iy, Iz: principal moments of inertia, kg m².
        gravity: g, m/s².
        yaw_moment_coefficient: k, m. Each rotor's drag moment is ``M_i = k F_i``, so
            ``u4 = M4 + M2 - M1 - M3 = k (F4 + F2 - F1 - F3)``. The paper does not give it;
            0.016 m is a typical propeller value.
        min_rotor_thrust, max_rotor_thrust: bounds on each rotor force F_i, N. The paper's
            MATLAB model has none (``-inf``/``inf``, the ``paper-literal`` preset).
        motor_time_constant: first-order lag of each rotor force, s (0 = instantaneous).
    """

    mass: float = 0.8
    arm_length: float = 0.12
    Ix: float = 0.04212
    Iy: float = 0.04212
    Iz: float = 0.08255
    gravity: float = 9.8
    yaw_moment_coefficient: float = 0.016
    min_rotor_thrust: float = -math.inf
    max_rotor_thrust: float = math.inf
    motor_time_constant: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass", "arm_length", "Ix", "Iy", "Iz", "gravity", "yaw_moment_coefficient"):
            positive(name, getattr(self, name))
        nonnegative("motor_time_constant", self.motor_time_constant)
        for name in ("min_rotor_thrust", "max_rotor_thrust"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"{name}: expected a number, got {v!r}")
        if self.min_rotor_thrust >= self.max_rotor_thrust:
            raise ValueError(
                f"max_rotor_thrust: must exceed min_rotor_thrust ({self.min_rotor_thrust}), "
                f"got {self.max_rotor_thrust}"
            )
        if 4 * self.max_rotor_thrust <= self.weight:
            raise ValueError(
                f"max_rotor_thrust: four rotors ({4 * self.max_rotor_thrust} N) cannot lift "
                f"the weight ({self.weight:.3f} N)"
            )

    @classmethod
    def paper_literal(cls) -> QuadrotorParams:
        """The paper's values with no actuator limits, as in its MATLAB simulation."""
        return cls()

    @classmethod
    def paper(cls, thrust_to_weight: float = 2.5) -> QuadrotorParams:
        """The paper's values with rotor thrust limits ``[0, F_max]``.

        ``F_max = thrust_to_weight * m g / 4``; typical vehicles have a ratio of 2 to 3.
        """
        return cls().with_thrust_to_weight(thrust_to_weight)

    def with_thrust_to_weight(self, thrust_to_weight: float) -> QuadrotorParams:
        """The same vehicle with rotor limits ``[0, thrust_to_weight * m g / 4]``."""
        ratio = finite("thrust_to_weight", thrust_to_weight)
        if ratio <= 1.0:
            raise ValueError(f"thrust_to_weight: must be > 1 to hover, got {ratio}")
        return replace(self, min_rotor_thrust=0.0, max_rotor_thrust=ratio * self.weight / 4.0)

    @property
    def weight(self) -> float:
        """m g, N."""
        return self.mass * self.gravity

    @property
    def has_rotor_limits(self) -> bool:
        return math.isfinite(self.min_rotor_thrust) or math.isfinite(self.max_rotor_thrust)

    @property
    def thrust_to_weight(self) -> float:
        return 4.0 * self.max_rotor_thrust / self.weight

    def scaled(self, mass: float = 1.0, inertia: float = 1.0) -> QuadrotorParams:
        """A copy with mass and inertias multiplied (model mismatch studies)."""
        return replace(self, mass=self.mass * positive("mass_scale", mass),
                       Ix=self.Ix * positive("inertia_scale", inertia),
                       Iy=self.Iy * inertia, Iz=self.Iz * inertia)
