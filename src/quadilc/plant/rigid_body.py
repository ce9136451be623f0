"""A higher-fidelity quadrotor: quaternion attitude, body rates, rotor-speed motors, rotor drag.

The paper's model (:mod:`quadilc.plant.dynamics`) treats the Euler-angle rates as body rates,
sets the rotor forces directly and has no aerodynamics. This plant is the rigid-body model
RotorPy 3.0.0 (``rotorpy/vehicles/multirotor.py``) integrates, written as compiled kernels:

* attitude as a unit quaternion ``q = [x, y, z, w]`` (scalar LAST, RotorPy's and scipy's
  order), rotating body vectors into the world frame (``v_world = R(q) v_body``);
* body rates ``ω = [p, q, r]`` (rad/s, body axes) with Euler's rigid-body equations
  ``I ω̇ = M − ω × I ω`` (full symmetric inertia; the paper's vehicle is diagonal);
* each rotor's speed ``Ω_i`` (rad/s) follows its command through a first-order lag,
  ``Ω̇_i = (Ω_cmd,i − Ω_i) / τ_m``, the command clipped to ``[Ω_min, Ω_max]``;
* rotor thrust ``T_i = k_η Ω_i²`` along body +z and yaw moment ``±k_m Ω_i²``;
* aerodynamics as RotorPy models them, through the body-frame airspeed (no wind here, so the
  airspeed is the body velocity ``v_b = Rᵀ v``) and each rotor's local airspeed
  ``v_i = v_b + ω × r_i``: rotor drag (the H force of Faessler, Franchi & Scaramuzza 2018)
  ``H_i = −Ω_i diag(k_d, k_d, k_z) v_i`` at each hub, parasitic frame drag
  ``D = −|v_b| diag(c_Dx, c_Dy, c_Dz) v_b``, translational lift
  ``k_h (v_i,x² + v_i,y²)`` added to each thrust and a flapping moment
  ``−k_flap Ω_i (v_i × e_z)``.

State (17,), one flat float array: position (3, world, m), velocity (3, world, m/s),
quaternion (4, [x y z w]), body rates (3, rad/s), rotor speeds (4, rad/s). World z is up.

The paper's input ``u = [u1 u2 u3 u4]`` maps to the collective thrust and body moments
``[u1, l u2, l u3, u4]`` (N, N·m), with ``l`` the contract's arm length
(:attr:`RigidBodyParams.input_arm_length`); the plant's own geometry allocates them to rotor
forces. For the + layout this is the paper's mixer (``u2 = F4 − F2``, ``u3 = F3 − F1``,
``u4 = k (F4 + F2 − F1 − F3)``); the X layout is RotorPy's (see :func:`layout_geometry`).
Disturbances ``d = [d_F (world, N), d_M (body, N·m)]`` enter as in the paper model: a force
``−d_F`` and a torque ``−d_M``.

Compiled building blocks (all ``numba.njit(cache=True)``) take a :class:`RigidBodyPlant`
bundle (a NamedTuple) built by :meth:`RigidBodyParams.bundle`:

* :func:`rigid_body_derivative` — ``f(x, Ω_cmd, d, plant, out)``;
* :func:`rigid_body_advance_period` — one control period, the contract of
  :func:`quadilc.plant.integrators.plant_period`;
* :func:`rigid_to_paper`, :func:`paper_to_rigid`, :func:`quat_to_euler_zyx`,
  :func:`euler_zyx_to_quat` (the Euler-angle rates of body rates and back are
  :mod:`quadilc.plant.rotations`').

:class:`RigidBodyQuadrotor` wraps them for Python callers and tests.

For the closed loop the module implements :func:`~quadilc.plant.integrators.plant_period`,
``plant_observe`` and ``plant_reset`` for :class:`RigidBodyPlant` and registers
``RigidBodyParams`` in ``PLANT_KERNELS`` (on import): the loop's plant state is the 17-state
plus the continuous yaw (:data:`LOOP_STATE_DIM`), its actuator state the rotor thrusts (N).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, NamedTuple

import numba
import numpy as np

from quadilc._dispatch import implements
from quadilc._validate import array_shape, finite, nonnegative, positive
from quadilc.plant.integrators import (
    PLANT_KERNELS,
    STATE_SIZES,
    plant_observe,
    plant_period,
    plant_reset,
)
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rotations import body_rates as _body_rates_of_euler
from quadilc.plant.rotations import euler_rates

STATE_DIM = 17
PAPER_STATE_DIM = 12
#: Slices of the rigid-body state.
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
QUATERNION = slice(6, 10)
BODY_RATES = slice(10, 13)
ROTOR_SPEEDS = slice(13, 17)
STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "qx", "qy", "qz", "qw", "p", "q", "r",
               "rotor1", "rotor2", "rotor3", "rotor4")

Layout = Literal["plus", "x"]

#: RotorPy 3.0.0's default vehicle (``rotorpy/vehicles/hummingbird_params.py``), the source of
#: the aerodynamic coefficients :meth:`RigidBodyParams.from_quadrotor` scales to other vehicles.
_HB_MASS, _HB_K_ETA, _HB_K_D, _HB_K_Z, _HB_K_H = 0.5, 5.57e-06, 1.19e-04, 2.32e-04, 3.39e-3
_HB_C_D = (0.5e-2, 0.5e-2, 1e-2)

#: RotorPy's gravity (hard-coded in its Multirotor and SE3Control), m/s².
ROTORPY_GRAVITY = 9.81


def layout_geometry(layout: Layout, arm_length: float
                    ) -> tuple[tuple[tuple[float, float, float], ...], tuple[float, ...]]:
    """Rotor positions (4 × 3, body frame, m) and yaw directions (4,) of a standard layout.

    Body axes: x forward, y left, z up. ``directions[i]`` is the sign of rotor i's reaction
    moment about body +z (``M_z,i = directions[i] k_m Ω_i²``).

    * ``"plus"``, the paper's numbering: rotor 1 on +x, 2 on −y, 3 on −x, 4 on +y, at
      distance ``arm_length``; directions ``(−1, +1, −1, +1)``. Then roll moment
      ``l (F4 − F2)``, pitch moment ``l (F3 − F1)``, yaw ``k (F4 + F2 − F1 − F3)``.
    * ``"x"``, RotorPy's numbering: rotor 1 front-left (+x, +y), 2 front-right (+x, −y),
      3 rear-right (−x, −y), 4 rear-left (−x, +y), on the diagonals at distance
      ``arm_length`` (``a = arm_length/√2`` per axis); directions ``(+1, −1, +1, −1)``. Then
      roll ``a (F1 − F2 − F3 + F4)``, pitch ``a (F3 + F4 − F1 − F2)``,
      yaw ``k (F1 − F2 + F3 − F4)``.
    """
    arm = positive("arm_length", arm_length)
    if layout == "plus":
        pos = ((arm, 0.0, 0.0), (0.0, -arm, 0.0), (-arm, 0.0, 0.0), (0.0, arm, 0.0))
        return pos, (-1.0, 1.0, -1.0, 1.0)
    if layout == "x":
        a = arm / math.sqrt(2.0)
        pos = ((a, a, 0.0), (a, -a, 0.0), (-a, -a, 0.0), (-a, a, 0.0))
        return pos, (1.0, -1.0, 1.0, -1.0)
    raise ValueError(f"layout: expected 'plus' or 'x', got {layout!r}")


@dataclass(frozen=True)
class RigidBodyParams:
    """Parameters of the rigid-body plant (RotorPy's vehicle-file quantities, SI units).

    Attributes:
        mass: kg.
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz: inertia about the centre of mass in body axes, kg m²
            (must be positive definite).
        gravity: m/s² (the paper uses 9.8, RotorPy 9.81).
        rotor_positions: four rotor hubs relative to the centre of mass, body frame, m.
        rotor_directions: four signs (±1) of each rotor's reaction moment about body +z.
        thrust_coefficient: k_η, N/(rad/s)²; ``T_i = k_η Ω_i²``.
        torque_coefficient: k_m, N·m/(rad/s)²; ``|M_z,i| = k_m Ω_i²`` (RotorPy's ``k_m``; not
            ``QuadrotorParams.yaw_moment_coefficient``, which is the ratio k = k_m/k_η in m).
        rotor_speed_min, rotor_speed_max: bounds on each rotor speed, rad/s.
        motor_time_constant: τ_m of the rotor-speed lag, s (0: rotors reach their command at
            once).
        rotor_drag_coefficient: k_d, N/(rad/s · m/s) = kg/rad; in-plane rotor drag.
        induced_inflow_coefficient: k_z, kg/rad; rotor drag along the rotor axis.
        translational_lift_coefficient: k_h, N/(m/s)².
        flapping_moment_coefficient: k_flap, N·m/(rad/s · m/s).
        parasitic_drag: (c_Dx, c_Dy, c_Dz), N/(m/s)², quadratic frame drag in body axes.
        input_arm_length: l of the paper's input contract, m: the body moments are
            ``[l u2, l u3, u4]``.
    """

    mass: float
    Ixx: float
    Iyy: float
    Izz: float
    rotor_positions: tuple[tuple[float, float, float], ...]
    rotor_directions: tuple[float, ...]
    thrust_coefficient: float
    torque_coefficient: float
    rotor_speed_max: float
    input_arm_length: float
    rotor_speed_min: float = 0.0
    motor_time_constant: float = 0.0
    gravity: float = 9.8
    Ixy: float = 0.0
    Ixz: float = 0.0
    Iyz: float = 0.0
    rotor_drag_coefficient: float = 0.0
    induced_inflow_coefficient: float = 0.0
    translational_lift_coefficient: float = 0.0
    flapping_moment_coefficient: float = 0.0
    parasitic_drag: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("mass", "Ixx", "Iyy", "Izz", "gravity", "thrust_coefficient",
                     "torque_coefficient", "rotor_speed_max", "input_arm_length"):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        for name in ("Ixy", "Ixz", "Iyz"):
            object.__setattr__(self, name, finite(name, getattr(self, name)))
        for name in ("rotor_speed_min", "motor_time_constant", "rotor_drag_coefficient",
                     "induced_inflow_coefficient", "translational_lift_coefficient",
                     "flapping_moment_coefficient"):
            object.__setattr__(self, name, nonnegative(name, getattr(self, name)))
        pos = np.asarray(self.rotor_positions, dtype=float)
        if pos.shape != (4, 3) or not np.all(np.isfinite(pos)):
            raise ValueError(f"rotor_positions: expected 4 finite (x, y, z) rows, got "
                             f"{self.rotor_positions!r}")
        object.__setattr__(self, "rotor_positions", tuple(tuple(map(float, r)) for r in pos))
        dirs = np.asarray(self.rotor_directions, dtype=float)
        if dirs.shape != (4,) or not np.all(np.abs(dirs) == 1.0):
            raise ValueError(f"rotor_directions: expected four values of +1 or -1, got "
                             f"{self.rotor_directions!r}")
        object.__setattr__(self, "rotor_directions", tuple(map(float, dirs)))
        drag = np.asarray(self.parasitic_drag, dtype=float)
        if drag.shape != (3,) or not np.all(np.isfinite(drag)) or np.any(drag < 0.0):
            raise ValueError(f"parasitic_drag: expected three finite values >= 0, got "
                             f"{self.parasitic_drag!r}")
        object.__setattr__(self, "parasitic_drag", tuple(map(float, drag)))
        if np.any(np.linalg.eigvalsh(self.inertia) <= 0.0):
            raise ValueError(f"Ixy: the inertia matrix {self.inertia.tolist()} is not positive "
                             "definite")
        if self.rotor_speed_min >= self.rotor_speed_max:
            raise ValueError(f"rotor_speed_max: must exceed rotor_speed_min "
                             f"({self.rotor_speed_min}), got {self.rotor_speed_max}")
        if np.linalg.cond(self.thrust_allocation) > 1e10:
            raise ValueError("rotor_positions: the rotors cannot produce independent thrust, "
                             "roll, pitch and yaw (singular allocation)")
        if 4.0 * self.max_rotor_thrust <= self.mass * self.gravity:
            raise ValueError(f"rotor_speed_max: four rotors at {self.rotor_speed_max} rad/s "
                             f"({4.0 * self.max_rotor_thrust:.3f} N) cannot lift the weight "
                             f"({self.mass * self.gravity:.3f} N)")

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_quadrotor(cls, params: QuadrotorParams, *, layout: Layout = "plus",
                       rotor_speed_max: float = 1000.0, motor_time_constant: float | None = None,
                       aerodynamics: bool = True, drag_scale: float = 1.0) -> RigidBodyParams:
        """The paper's vehicle ``params`` as a rigid body with rotor-speed motors.

        ``k_η = max_rotor_thrust / rotor_speed_max²`` and ``Ω_min = √(min_rotor_thrust/k_η)``,
        so the rotor force limits are exactly ``params``'; ``k_m = k_η k`` (k the
        ``params.yaw_moment_coefficient``) keeps the paper's ``M_i = k F_i``. The + layout puts
        the rotors at ``arm_length`` as the paper numbers them; ``"x"`` puts them on the
        diagonals at the same distance. ``motor_time_constant`` (s) defaults to ``params``'
        (there a lag on rotor force, here on rotor speed). With ``aerodynamics``, the
        rotor-drag, inflow, translational-lift and frame-drag coefficients give the same
        aerodynamic acceleration per unit airspeed at hover as RotorPy's Hummingbird (its
        default vehicle):
        ``k_d, k_z`` scaled by mass and inversely by hover rotor speed, ``k_h, c_D`` by mass;
        ``drag_scale`` (>= 0) multiplies all four (a draggier or sleeker airframe).

        Raises ``ValueError`` when ``params`` has no finite upper rotor limit (the
        ``paper-literal`` preset) or allows negative rotor thrust: a spinning rotor only pushes.
        """
        if not math.isfinite(params.max_rotor_thrust):
            raise ValueError("max_rotor_thrust: the rigid-body plant needs a finite rotor force "
                             "limit (use QuadrotorParams.paper())")
        if params.min_rotor_thrust < 0.0:
            raise ValueError(f"min_rotor_thrust: a rotor cannot pull, got "
                             f"{params.min_rotor_thrust}")
        w_max = positive("rotor_speed_max", rotor_speed_max)
        k_eta = params.max_rotor_thrust / w_max**2
        w_min = math.sqrt(params.min_rotor_thrust / k_eta)
        pos, dirs = layout_geometry(layout, params.arm_length)
        tau = (params.motor_time_constant if motor_time_constant is None
               else nonnegative("motor_time_constant", motor_time_constant))
        aero: dict[str, Any] = {}
        scale = nonnegative("drag_scale", drag_scale)
        if aerodynamics:
            hover_hb = math.sqrt(_HB_MASS * ROTORPY_GRAVITY / (4.0 * _HB_K_ETA))
            hover = math.sqrt(params.weight / (4.0 * k_eta))
            m_ratio = params.mass / _HB_MASS
            aero = {"rotor_drag_coefficient": scale * _HB_K_D * m_ratio * hover_hb / hover,
                    "induced_inflow_coefficient": scale * _HB_K_Z * m_ratio * hover_hb / hover,
                    "translational_lift_coefficient": scale * _HB_K_H * m_ratio,
                    "parasitic_drag": tuple(scale * c * m_ratio for c in _HB_C_D)}
        return cls(mass=params.mass, Ixx=params.Ix, Iyy=params.Iy, Izz=params.Iz,
                   gravity=params.gravity, rotor_positions=pos, rotor_directions=dirs,
                   thrust_coefficient=k_eta,
                   torque_coefficient=k_eta * params.yaw_moment_coefficient,
                   rotor_speed_min=w_min, rotor_speed_max=w_max, motor_time_constant=tau,
                   input_arm_length=params.arm_length, **aero)

    @classmethod
    def from_rotorpy(cls, quad_params: Mapping[str, Any], *,
                     input_arm_length: float | None = None,
                     gravity: float = ROTORPY_GRAVITY) -> RigidBodyParams:
        """A RotorPy vehicle-file dictionary (e.g. ``rotorpy.vehicles.hummingbird_params``).

        ``input_arm_length`` (m) defaults to the largest hub distance from the centre of mass.
        RotorPy's optional keys default as RotorPy defaults them (0); ``motor_noise_std`` and
        the low-level controller gains are not plant parameters and are ignored.
        """
        try:
            if int(quad_params["num_rotors"]) != 4:
                raise ValueError(f"num_rotors: only quadrotors are modelled, got "
                                 f"{quad_params['num_rotors']}")
            rotors = quad_params["rotor_pos"]
            pos = tuple((float(r[0]), float(r[1]), float(r[2]))
                        for r in (np.asarray(rotors[k], dtype=float).reshape(3)
                                  for k in rotors))
            dirs = tuple(float(v) for v in np.asarray(quad_params["rotor_directions"]))
            arm = (max(math.hypot(*p) for p in pos) if input_arm_length is None
                   else input_arm_length)
            return cls(
                mass=quad_params["mass"], Ixx=quad_params["Ixx"], Iyy=quad_params["Iyy"],
                Izz=quad_params["Izz"], Ixy=quad_params.get("Ixy", 0.0),
                Ixz=quad_params.get("Ixz", 0.0), Iyz=quad_params.get("Iyz", 0.0),
                gravity=gravity, rotor_positions=pos, rotor_directions=dirs,
                thrust_coefficient=quad_params["k_eta"], torque_coefficient=quad_params["k_m"],
                rotor_speed_min=quad_params["rotor_speed_min"],
                rotor_speed_max=quad_params["rotor_speed_max"],
                motor_time_constant=quad_params["tau_m"],
                rotor_drag_coefficient=quad_params.get("k_d", 0.0),
                induced_inflow_coefficient=quad_params.get("k_z", 0.0),
                translational_lift_coefficient=quad_params.get("k_h", 0.0),
                flapping_moment_coefficient=quad_params.get("k_flap", 0.0),
                parasitic_drag=(quad_params.get("c_Dx", 0.0), quad_params.get("c_Dy", 0.0),
                                quad_params.get("c_Dz", 0.0)),
                input_arm_length=arm)
        except KeyError as exc:
            raise ValueError(f"{exc.args[0]}: missing from the RotorPy vehicle parameters"
                             ) from None

    def to_rotorpy(self, *, kp_att: float | tuple[float, float, float] = 310.0,
                   kd_att: float | tuple[float, float, float] = 57.0, k_w: float = 1.0,
                   k_v: float = 10.0) -> dict[str, Any]:
        """This vehicle as a RotorPy vehicle-file dictionary (for ``Multirotor``/``SE3Control``).

        The gains are RotorPy's low-level loops (``cmd_ctbr`` rate gain ``k_w``, 1/s;
        ``cmd_vel`` gain ``k_v``, 1/s; attitude PD ``kp_att`` 1/s², ``kd_att`` 1/s, used by
        ``cmd_ctatt`` and SE3Control, a scalar or one per body axis), not plant physics; the
        defaults are RotorPy's. RotorPy has no gravity parameter (9.81 m/s²; see
        :class:`quadilc.plant.rotorpy_backend.RotorPyPlant`).
        """
        gains = {}
        for name, value in (("kp_att", kp_att), ("kd_att", kd_att)):
            arr = np.asarray(value, dtype=float)
            if arr.shape not in ((), (3,)) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"{name}: expected a gain >= 0 or three of them, got {value!r}")
            gains[name] = float(arr) if arr.shape == () else arr
        if self.motor_time_constant <= 0.0:
            raise ValueError("motor_time_constant: RotorPy needs a motor lag > 0 s")
        return {
            "mass": self.mass, "Ixx": self.Ixx, "Iyy": self.Iyy, "Izz": self.Izz,
            "Ixy": self.Ixy, "Ixz": self.Ixz, "Iyz": self.Iyz,
            "num_rotors": 4,
            "rotor_pos": {f"r{i + 1}": np.array(p) for i, p in enumerate(self.rotor_positions)},
            "rotor_directions": np.array(self.rotor_directions),
            "rI": np.zeros(3),
            "c_Dx": self.parasitic_drag[0], "c_Dy": self.parasitic_drag[1],
            "c_Dz": self.parasitic_drag[2],
            "k_eta": self.thrust_coefficient, "k_m": self.torque_coefficient,
            "k_d": self.rotor_drag_coefficient, "k_z": self.induced_inflow_coefficient,
            "k_h": self.translational_lift_coefficient,
            "k_flap": self.flapping_moment_coefficient,
            "tau_m": self.motor_time_constant,
            "rotor_speed_min": self.rotor_speed_min, "rotor_speed_max": self.rotor_speed_max,
            "motor_noise_std": 0.0,
            "k_w": nonnegative("k_w", k_w), "k_v": nonnegative("k_v", k_v), **gains,
        }

    def without_aerodynamics(self) -> RigidBodyParams:
        """The same vehicle with every aerodynamic coefficient 0 (RotorPy's ``aero=False``)."""
        return replace(self, rotor_drag_coefficient=0.0, induced_inflow_coefficient=0.0,
                       translational_lift_coefficient=0.0, flapping_moment_coefficient=0.0,
                       parasitic_drag=(0.0, 0.0, 0.0))

    # ------------------------------------------------------------------ derived
    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix, kg m², (3, 3)."""
        return np.array([[self.Ixx, self.Ixy, self.Ixz],
                         [self.Ixy, self.Iyy, self.Iyz],
                         [self.Ixz, self.Iyz, self.Izz]])

    @property
    def thrust_allocation(self) -> np.ndarray:
        """``[T, M_x, M_y, M_z] = A F`` from rotor thrusts F (N), shape (4, 4) (RotorPy's
        ``f_to_TM``)."""
        pos = np.asarray(self.rotor_positions)
        k = self.torque_coefficient / self.thrust_coefficient
        return np.vstack([np.ones(4), pos[:, 1], -pos[:, 0], k * np.asarray(self.rotor_directions)])

    @property
    def input_mixer(self) -> np.ndarray:
        """``u = G F``: the paper's input from rotor thrusts F (N), shape (4, 4).

        Rows: ``u1 = ΣF``, ``u2 = M_x / l``, ``u3 = M_y / l``, ``u4 = M_z`` with ``l`` the
        :attr:`input_arm_length`. For the + layout this is
        :func:`quadilc.plant.mixer.mixer_matrix`.
        """
        scale = np.array([1.0, 1.0 / self.input_arm_length, 1.0 / self.input_arm_length, 1.0])
        return scale[:, None] * self.thrust_allocation

    @property
    def min_rotor_thrust(self) -> float:
        """``k_η Ω_min²``, N."""
        return self.thrust_coefficient * self.rotor_speed_min**2

    @property
    def max_rotor_thrust(self) -> float:
        """``k_η Ω_max²``, N."""
        return self.thrust_coefficient * self.rotor_speed_max**2

    @property
    def hover_rotor_speed(self) -> float:
        """The equal rotor speed that holds a level hover without drag, rad/s.

        Exact for a vehicle whose centre of mass lies at the rotors' centroid (both built-in
        layouts); otherwise the hover needs unequal speeds.
        """
        return math.sqrt(self.mass * self.gravity / (4.0 * self.thrust_coefficient))

    def bundle(self) -> RigidBodyPlant:
        """The parameters as the compiled kernels read them."""
        inertia = self.inertia
        mixer = self.input_mixer
        return RigidBodyPlant(
            mass=float(self.mass), gravity=float(self.gravity),
            inertia=inertia, inertia_inv=np.linalg.inv(inertia),
            rotor_positions=np.ascontiguousarray(self.rotor_positions, dtype=float),
            rotor_directions=np.asarray(self.rotor_directions, dtype=float),
            thrust_coefficient=float(self.thrust_coefficient),
            torque_coefficient=float(self.torque_coefficient),
            rotor_speed_min=float(self.rotor_speed_min),
            rotor_speed_max=float(self.rotor_speed_max),
            motor_time_constant=float(self.motor_time_constant),
            rotor_drag_coefficient=float(self.rotor_drag_coefficient),
            induced_inflow_coefficient=float(self.induced_inflow_coefficient),
            translational_lift_coefficient=float(self.translational_lift_coefficient),
            flapping_moment_coefficient=float(self.flapping_moment_coefficient),
            parasitic_drag=np.asarray(self.parasitic_drag, dtype=float),
            input_arm_length=float(self.input_arm_length),
            input_to_forces=np.ascontiguousarray(np.linalg.inv(mixer)),
            forces_to_input=np.ascontiguousarray(mixer))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


class RigidBodyPlant(NamedTuple):
    """:class:`RigidBodyParams` as the compiled kernels read them (built by ``bundle()``).

    The closed loop's generic plant functions dispatch on this class at compile time
    (:func:`quadilc._dispatch.implements`).
    Units as in :class:`RigidBodyParams`; ``input_to_forces`` (4, 4) maps the paper's input
    to rotor thrusts (N) and ``forces_to_input`` (4, 4) back.
    """

    mass: float
    gravity: float
    inertia: np.ndarray  # (3, 3)
    inertia_inv: np.ndarray  # (3, 3)
    rotor_positions: np.ndarray  # (4, 3)
    rotor_directions: np.ndarray  # (4,)
    thrust_coefficient: float
    torque_coefficient: float
    rotor_speed_min: float
    rotor_speed_max: float
    motor_time_constant: float
    rotor_drag_coefficient: float
    induced_inflow_coefficient: float
    translational_lift_coefficient: float
    flapping_moment_coefficient: float
    parasitic_drag: np.ndarray  # (3,)
    input_arm_length: float
    input_to_forces: np.ndarray  # (4, 4)
    forces_to_input: np.ndarray  # (4, 4)


# ---------------------------------------------------------------------- compiled kernels
@numba.njit(cache=True)
def _rigid_rows(x, d, plant, out):  # type: ignore[no-untyped-def]
    """Rows 0..12 of dx/dt (position, velocity, quaternion, body rates) at x's rotor speeds."""
    qx, qy, qz, qw = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    # body-to-world rotation as scalars (no allocation in the innermost kernel)
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qz * qw)
    r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # body-frame airspeed (no wind): R^T v
    vb0 = r00 * x[3] + r10 * x[4] + r20 * x[5]
    vb1 = r01 * x[3] + r11 * x[4] + r21 * x[5]
    vb2 = r02 * x[3] + r12 * x[4] + r22 * x[5]
    k_eta = plant.thrust_coefficient
    k_m = plant.torque_coefficient
    k_d = plant.rotor_drag_coefficient
    k_z = plant.induced_inflow_coefficient
    k_h = plant.translational_lift_coefficient
    k_flap = plant.flapping_moment_coefficient
    pos = plant.rotor_positions
    fb0 = 0.0
    fb1 = 0.0
    fb2 = 0.0
    mb0 = 0.0
    mb1 = 0.0
    mb2 = 0.0
    for i in range(4):
        om = x[13 + i]
        rx, ry, rz = pos[i, 0], pos[i, 1], pos[i, 2]
        # the hub's airspeed: body airspeed plus omega x r_i
        la0 = vb0 + wy * rz - wz * ry
        la1 = vb1 + wz * rx - wx * rz
        la2 = vb2 + wx * ry - wy * rx
        f0 = -om * k_d * la0
        f1 = -om * k_d * la1
        f2 = k_eta * om * om + k_h * (la0 * la0 + la1 * la1) - om * k_z * la2
        fb0 += f0
        fb1 += f1
        fb2 += f2
        # r_i x f_i, reaction moment, flapping moment -k_flap om (la x e_z)
        mb0 += ry * f2 - rz * f1 - k_flap * om * la1
        mb1 += rz * f0 - rx * f2 + k_flap * om * la0
        mb2 += rx * f1 - ry * f0 + plant.rotor_directions[i] * k_m * om * om
    speed = math.sqrt(vb0 * vb0 + vb1 * vb1 + vb2 * vb2)
    cd = plant.parasitic_drag
    fb0 -= speed * cd[0] * vb0
    fb1 -= speed * cd[1] * vb1
    fb2 -= speed * cd[2] * vb2
    m = plant.mass
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (r00 * fb0 + r01 * fb1 + r02 * fb2 - d[0]) / m
    out[4] = (r10 * fb0 + r11 * fb1 + r12 * fb2 - d[1]) / m
    out[5] = (r20 * fb0 + r21 * fb1 + r22 * fb2 - d[2]) / m - plant.gravity
    # quaternion [x y z w]: qdot = 1/2 [w omega + v x omega, -v . omega]
    out[6] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[7] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[8] = 0.5 * (qw * wz + qx * wy - qy * wx)
    out[9] = -0.5 * (qx * wx + qy * wy + qz * wz)
    inertia = plant.inertia
    h0 = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    h1 = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    h2 = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    t0 = mb0 - d[3] - (wy * h2 - wz * h1)
    t1 = mb1 - d[4] - (wz * h0 - wx * h2)
    t2 = mb2 - d[5] - (wx * h1 - wy * h0)
    inv = plant.inertia_inv
    out[10] = inv[0, 0] * t0 + inv[0, 1] * t1 + inv[0, 2] * t2
    out[11] = inv[1, 0] * t0 + inv[1, 1] * t1 + inv[1, 2] * t2
    out[12] = inv[2, 0] * t0 + inv[2, 1] * t1 + inv[2, 2] * t2


@numba.njit(cache=True)
def rigid_body_derivative(x, rotor_speed_cmd, d, plant, out):  # type: ignore[no-untyped-def]
    """Write dx/dt (17,) into ``out`` for state ``x`` (17,).

    ``rotor_speed_cmd`` (4,) is the commanded rotor speeds, rad/s, clipped to the plant's
    speed range as RotorPy clips them; ``d`` (6,) the disturbance (world force N, body torque
    N·m, entering with a minus sign). Thrust, drag and moments use the rotor speeds in ``x``.
    With ``motor_time_constant == 0`` the rotor-speed rows are 0 (the rotors are taken to sit
    at their command; :func:`rigid_body_advance_period` puts them there).
    """
    _rigid_rows(x, d, plant, out)
    tau = plant.motor_time_constant
    for i in range(4):
        if tau > 0.0:
            c = min(max(rotor_speed_cmd[i], plant.rotor_speed_min), plant.rotor_speed_max)
            out[13 + i] = (c - x[13 + i]) / tau
        else:
            out[13 + i] = 0.0


@numba.njit(cache=True)
def rotor_speed_command(u_cmd, plant, ceiling, efficiency, out):  # type: ignore[no-untyped-def]
    """Rotor-speed commands (4,), rad/s, for the paper's input ``u_cmd`` (4,).

    The input is allocated to rotor thrusts by the plant's geometry, each clipped to
    ``[k_η Ω_min², min(k_η Ω_max², ceiling)]`` (``ceiling`` N: a fault may lower the rotors'
    maximum force) and scaled by ``efficiency[i]`` (a damaged rotor), then ``Ω = √(F / k_η)``.
    """
    a = plant.input_to_forces
    k_eta = plant.thrust_coefficient
    f_min = k_eta * plant.rotor_speed_min * plant.rotor_speed_min
    f_max = min(k_eta * plant.rotor_speed_max * plant.rotor_speed_max, ceiling)
    for i in range(4):
        f = a[i, 0] * u_cmd[0] + a[i, 1] * u_cmd[1] + a[i, 2] * u_cmd[2] + a[i, 3] * u_cmd[3]
        f = max(min(f, f_max), f_min) * efficiency[i]
        out[i] = math.sqrt(max(f, 0.0) / k_eta)


@numba.njit(cache=True)
def input_from_rotor_speeds(rotor_speeds, plant, out):  # type: ignore[no-untyped-def]
    """The paper's input (4,) the rotors' thrust and reaction moments produce (no aero)."""
    g = plant.forces_to_input
    k_eta = plant.thrust_coefficient
    for j in range(4):
        s = 0.0
        for i in range(4):
            s += g[j, i] * k_eta * rotor_speeds[i] * rotor_speeds[i]
        out[j] = s


@numba.njit(cache=True)
def rigid_body_advance_period(x, u_cmd, d_half, dt, n_sub, plant, ceiling, efficiency):  # type: ignore[no-untyped-def]
    """Advance the rigid-body state ``x`` (17,) in place over ``n_sub`` RK4 steps of ``dt`` s.

    The contract of :func:`quadilc.plant.integrators.plant_period`: the commanded paper input
    ``u_cmd`` (4,) is held over the period and turned into rotor-speed commands
    (:func:`rotor_speed_command`, rotor force ``ceiling`` N, ``efficiency`` (4,)); ``d_half``
    (2 n_sub + 1, 6) is the disturbance at half-step times. The rotor-speed lag is solved
    exactly (so every RK4 stage sees the exact rotor speeds); the quaternion is renormalised
    after each step. Returns the input the rotors applied at the start of the period (4,)
    (:func:`input_from_rotor_speeds`).
    """
    cmd = np.empty(4)
    rotor_speed_command(u_cmd, plant, ceiling, efficiency, cmd)
    tau = plant.motor_time_constant
    if tau <= 0.0:
        for i in range(4):
            x[13 + i] = cmd[i]
    applied = np.empty(4)
    input_from_rotor_speeds(x[13:17], plant, applied)
    k1 = np.empty(17)
    k2 = np.empty(17)
    k3 = np.empty(17)
    k4 = np.empty(17)
    xs = np.empty(17)
    w_mid = np.empty(4)
    w_end = np.empty(4)
    a_half = math.exp(-0.5 * dt / tau) if tau > 0.0 else 0.0
    for s in range(n_sub):
        for i in range(4):
            w_mid[i] = cmd[i] + (x[13 + i] - cmd[i]) * a_half
            w_end[i] = cmd[i] + (w_mid[i] - cmd[i]) * a_half
        _rigid_rows(x, d_half[2 * s], plant, k1)
        for i in range(13):
            xs[i] = x[i] + 0.5 * dt * k1[i]
        for i in range(4):
            xs[13 + i] = w_mid[i]
        _rigid_rows(xs, d_half[2 * s + 1], plant, k2)
        for i in range(13):
            xs[i] = x[i] + 0.5 * dt * k2[i]
        _rigid_rows(xs, d_half[2 * s + 1], plant, k3)
        for i in range(13):
            xs[i] = x[i] + dt * k3[i]
        for i in range(4):
            xs[13 + i] = w_end[i]
        _rigid_rows(xs, d_half[2 * s + 2], plant, k4)
        for i in range(13):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(4):
            x[13 + i] = w_end[i]
        # RK4 does not preserve |q| = 1; renormalise as RotorPy does after each step
        n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        for i in range(6, 10):
            x[i] /= n
    return applied


@numba.njit(cache=True)
def quat_to_euler_zyx(q, out):  # type: ignore[no-untyped-def]
    """Z-Y-X Euler angles [φ θ ψ] (rad) of quaternion ``q`` [x y z w] into ``out`` (3,).

    ``R(q) = R_z(ψ) R_y(θ) R_x(φ)``, the paper's attitude; ψ in (−π, π], θ in [−π/2, π/2].
    """
    qx, qy, qz, qw = q[0], q[1], q[2], q[3]
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    s = 2.0 / n2
    r20 = s * (qx * qz - qy * qw)
    r21 = s * (qy * qz + qx * qw)
    r22 = 1.0 - s * (qx * qx + qy * qy)
    r10 = s * (qx * qy + qz * qw)
    r00 = 1.0 - s * (qy * qy + qz * qz)
    out[0] = math.atan2(r21, r22)
    out[1] = math.asin(min(max(-r20, -1.0), 1.0))
    out[2] = math.atan2(r10, r00)


@numba.njit(cache=True)
def euler_zyx_to_quat(phi, theta, psi, out):  # type: ignore[no-untyped-def]
    """Quaternion [x y z w] (w ≥ 0) of ``R_z(ψ) R_y(θ) R_x(φ)`` into ``out`` (4,)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    w = cy * cp * cr + sy * sp * sr
    sign = 1.0 if w >= 0.0 else -1.0
    out[0] = sign * (cy * cp * sr - sy * sp * cr)
    out[1] = sign * (cy * sp * cr + sy * cp * sr)
    out[2] = sign * (sy * cp * cr - cy * sp * sr)
    out[3] = sign * w


@numba.njit(cache=True)
def rigid_to_paper(x, psi_near, out):  # type: ignore[no-untyped-def]
    """The paper's 12-state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` of rigid-body state ``x`` (17,).

    ψ is taken on the branch ``ψ + 2πn`` nearest ``psi_near`` (rad; pass the previous ψ to
    keep a flown yaw continuous). Euler-angle rates, not body rates, in ``out[9:12]``.
    """
    e = np.empty(3)
    quat_to_euler_zyx(x[6:10], e)
    out[0] = x[0]
    out[1] = x[1]
    out[2] = x[2]
    out[3] = e[0]
    out[4] = e[1]
    out[5] = e[2] + 2.0 * math.pi * math.floor((psi_near - e[2]) / (2.0 * math.pi) + 0.5)
    out[6] = x[3]
    out[7] = x[4]
    out[8] = x[5]
    rates = np.empty(3)
    euler_rates(e[0], e[1], x[10], x[11], x[12], rates)
    out[9] = rates[0]
    out[10] = rates[1]
    out[11] = rates[2]


@numba.njit(cache=True)
def paper_to_rigid(x12, rotor_speeds, out):  # type: ignore[no-untyped-def]
    """Rigid-body state (17,) of the paper's 12-state ``x12`` with ``rotor_speeds`` (4,)."""
    for i in range(3):
        out[i] = x12[i]
        out[3 + i] = x12[6 + i]
    euler_zyx_to_quat(x12[3], x12[4], x12[5], out[6:10])
    rates = np.empty(3)
    _body_rates_of_euler(x12[3], x12[4], x12[9:12], rates)
    for i in range(3):
        out[10 + i] = rates[i]
    for i in range(4):
        out[13 + i] = rotor_speeds[i]


@numba.njit(cache=True)
def _batch_derivative(x, cmd, d, plant, out):  # type: ignore[no-untyped-def]
    for k in range(x.shape[0]):
        rigid_body_derivative(x[k], cmd[k], d[k], plant, out[k])


# ---------------------------------------------------------------------- the closed loop's plant
#: Size of the plant state the closed loop keeps for this plant: the 17-state, then the yaw
#: ψ (rad) of the last period on its continuous branch (the quaternion alone gives ψ only in
#: (−π, π]; the controllers need it unwrapped, as the paper plant's state has it).
LOOP_STATE_DIM = STATE_DIM + 1


@numba.njit(cache=True, inline="always")
def _unwrap_near(angle, near):  # type: ignore[no-untyped-def]
    return angle + 2.0 * math.pi * math.floor((near - angle) / (2.0 * math.pi) + 0.5)


@implements(plant_period, RigidBodyPlant)
def _loop_period(plant, x, actuator, u_cmd, d_half, dt, n_sub, ceiling, efficiency):  # type: ignore[no-untyped-def]
    # x: (18,) loop state; actuator: (4,) rotor thrusts k_η Ω², N, written at the period's end
    applied = rigid_body_advance_period(x[:STATE_DIM], u_cmd, d_half, dt, n_sub, plant,
                                        ceiling, efficiency)
    e = np.empty(3)
    quat_to_euler_zyx(x[6:10], e)
    x[STATE_DIM] = _unwrap_near(e[2], x[STATE_DIM])
    for i in range(4):
        actuator[i] = plant.thrust_coefficient * x[13 + i] * x[13 + i]
    return applied


@implements(plant_observe, RigidBodyPlant)
def _loop_observe(plant, x, out):  # type: ignore[no-untyped-def]
    rigid_to_paper(x[:STATE_DIM], x[STATE_DIM], out)


@implements(plant_reset, RigidBodyPlant)
def _loop_reset(plant, x, actuator, state12, forces):  # type: ignore[no-untyped-def]
    # rotor forces (N) become the rotor speeds that produce them, inside the speed range
    speeds = np.empty(4)
    for i in range(4):
        w = math.sqrt(max(forces[i], 0.0) / plant.thrust_coefficient)
        speeds[i] = min(max(w, plant.rotor_speed_min), plant.rotor_speed_max)
        actuator[i] = plant.thrust_coefficient * speeds[i] * speeds[i]
    paper_to_rigid(state12, speeds, x[:STATE_DIM])
    x[STATE_DIM] = state12[5]


STATE_SIZES[RigidBodyPlant] = (LOOP_STATE_DIM, 4)
PLANT_KERNELS[RigidBodyParams] = RigidBodyParams.bundle


_HEALTHY = np.ones(4)


def _check_finite(name: str, arr: np.ndarray) -> np.ndarray:
    """``arr`` (17,) unchanged, or ``FloatingPointError`` naming the non-finite entries."""
    if not np.all(np.isfinite(arr)):
        bad = ", ".join(STATE_NAMES[i] for i in np.flatnonzero(~np.isfinite(arr)))
        raise FloatingPointError(f"{name}: not finite in {bad}")
    return arr


# ---------------------------------------------------------------------- Python wrapper
@dataclass(frozen=True)
class RigidBodyQuadrotor:
    """The rigid-body plant for Python callers: parameters only, state passed in and out.

    States are (17,) arrays in the layout of this module (position, velocity, quaternion
    [x y z w], body rates, rotor speeds); see the module docstring for units and frames.
    """

    params: RigidBodyParams
    #: The compiled kernels' parameter bundle, built from ``params``.
    plant: RigidBodyPlant = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "plant", self.params.bundle())

    def derivatives(self, state: np.ndarray, rotor_speed_cmd: np.ndarray,
                    d: np.ndarray | None = None) -> np.ndarray:
        """dx/dt for ``state`` (..., 17), ``rotor_speed_cmd`` (..., 4) rad/s, ``d`` (..., 6).

        Leading dimensions broadcast; returns the broadcast leading shape + (17,).
        """
        x = array_shape("state", state, (STATE_DIM,))
        c = array_shape("rotor_speed_cmd", rotor_speed_cmd, (4,))
        dd = np.zeros(6) if d is None else array_shape("d", d, (6,))
        lead = np.broadcast_shapes(x.shape[:-1], c.shape[:-1], dd.shape[:-1])
        xb = np.ascontiguousarray(np.broadcast_to(x, lead + (STATE_DIM,))).reshape(-1, STATE_DIM)
        cb = np.ascontiguousarray(np.broadcast_to(c, lead + (4,))).reshape(-1, 4)
        db = np.ascontiguousarray(np.broadcast_to(dd, lead + (6,))).reshape(-1, 6)
        out = np.empty_like(xb)
        _batch_derivative(xb, cb, db, self.plant, out)
        return out.reshape(lead + (STATE_DIM,))

    def advance(self, state: np.ndarray, u: np.ndarray, dt: float, n_sub: int = 1,
                d_half: np.ndarray | None = None, efficiency: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """One control period of ``n_sub`` RK4 steps of ``dt`` s with ``u`` (4,) held.

        ``d_half`` (2 n_sub + 1, 6) defaults to zero, ``efficiency`` (4,) to healthy rotors.
        Returns (new state (17,), applied input (4,)); raises ``FloatingPointError`` if the
        state stops being finite.
        """
        x = np.array(array_shape("state", state, (STATE_DIM,)).reshape(STATE_DIM))
        uu = np.ascontiguousarray(array_shape("u", u, (4,)).reshape(4))
        step = positive("dt", dt)
        if isinstance(n_sub, bool) or int(n_sub) != n_sub or n_sub < 1:
            raise ValueError(f"n_sub: expected an integer >= 1, got {n_sub!r}")
        n = int(n_sub)
        dh = (np.zeros((2 * n + 1, 6)) if d_half is None
              else np.ascontiguousarray(d_half, dtype=float))
        if dh.shape != (2 * n + 1, 6):
            raise ValueError(f"d_half: expected shape {(2 * n + 1, 6)}, got {dh.shape}")
        eff = _HEALTHY if efficiency is None else np.ascontiguousarray(efficiency, dtype=float)
        if eff.shape != (4,):
            raise ValueError(f"efficiency: expected shape (4,), got {eff.shape}")
        applied = rigid_body_advance_period(x, uu, dh, step, n, self.plant, math.inf, eff)
        return _check_finite("state", x), applied

    def simulate(self, state: np.ndarray, u: np.ndarray, dt: float, n_sub: int, periods: int
                 ) -> np.ndarray:
        """States after each of ``periods`` control periods with ``u`` (4,) held, no
        disturbance; shape (periods + 1, 17), the first row ``state``."""
        out = np.empty((periods + 1, STATE_DIM))
        out[0] = state
        for k in range(periods):
            out[k + 1], _ = self.advance(out[k], u, dt, n_sub)
        return out

    def rotor_speed_command(self, u: np.ndarray, efficiency: np.ndarray | None = None
                            ) -> np.ndarray:
        """Rotor-speed commands (4,), rad/s, for the paper's input ``u`` (4,)."""
        out = np.empty(4)
        eff = _HEALTHY if efficiency is None else np.ascontiguousarray(efficiency, dtype=float)
        rotor_speed_command(np.ascontiguousarray(array_shape("u", u, (4,)).reshape(4)),
                            self.plant, math.inf, eff, out)
        return out

    def input_from_rotor_speeds(self, rotor_speeds: np.ndarray) -> np.ndarray:
        """The paper's input (4,) produced by ``rotor_speeds`` (4,), rad/s (no aero)."""
        out = np.empty(4)
        input_from_rotor_speeds(np.ascontiguousarray(
            array_shape("rotor_speeds", rotor_speeds, (4,)).reshape(4)), self.plant, out)
        return out

    def hover_state(self, position: np.ndarray | None = None, yaw: float = 0.0) -> np.ndarray:
        """Level, still state at ``position`` (3,) m and ``yaw`` rad, rotors at hover speed."""
        x12 = np.zeros(12)
        if position is not None:
            x12[:3] = array_shape("position", position, (3,)).reshape(3)
        x12[5] = finite("yaw", yaw)
        return self.from_paper_state(x12)

    def from_paper_state(self, state12: np.ndarray, rotor_speeds: np.ndarray | None = None
                         ) -> np.ndarray:
        """Rigid-body state (17,) of a paper 12-state; rotors default to the hover speed."""
        return paper_state_to_rigid(state12, np.full(4, self.params.hover_rotor_speed)
                                    if rotor_speeds is None else rotor_speeds)


def paper_state_to_rigid(state12: np.ndarray, rotor_speeds: np.ndarray) -> np.ndarray:
    """Python form of :func:`paper_to_rigid`: (12,) paper state, (4,) rad/s → (17,)."""
    x12 = np.ascontiguousarray(array_shape("state12", state12, (12,)).reshape(12))
    w = np.ascontiguousarray(array_shape("rotor_speeds", rotor_speeds, (4,)).reshape(4))
    if abs(math.cos(x12[4])) < 1e-9:
        raise ValueError(f"state12: pitch θ = {x12[4]} rad is at the Euler-angle singularity")
    out = np.empty(STATE_DIM)
    paper_to_rigid(x12, w, out)
    return _check_finite("state12", out)


def rigid_state_to_paper(state: np.ndarray, psi_near: float = 0.0) -> np.ndarray:
    """Python form of :func:`rigid_to_paper`: (17,) → paper 12-state (12,).

    Raises ``ValueError`` at the Euler-angle singularity (pitch ±90°), where the Euler-angle
    rates are undefined.
    """
    x = np.ascontiguousarray(array_shape("state", state, (STATE_DIM,)).reshape(STATE_DIM))
    out = np.empty(PAPER_STATE_DIM)
    rigid_to_paper(x, finite("psi_near", psi_near), out)
    if abs(math.cos(out[4])) < 1e-9 or not np.all(np.isfinite(out)):
        raise ValueError(f"state: pitch θ = {out[4]} rad is at the Euler-angle singularity")
    return out


def body_rates(state: np.ndarray) -> np.ndarray:
    """The gyro: body rates [p q r] (rad/s, body axes) of rigid-body state(s) (..., 17)."""
    return np.array(array_shape("state", state, (STATE_DIM,))[..., BODY_RATES])
