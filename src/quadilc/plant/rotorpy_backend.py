"""RotorPy 3.0.0 as an optional plant, and its SE3Control as the peer baseline.

``pip install 'quadilc[rotorpy]'`` (RotorPy needs no torch for what is used here; this module
never imports ``rotorpy.wind`` or ``rotorpy.simulate``, which do).

:class:`RotorPyPlant` flies RotorPy's ``Multirotor`` (its rigid body, first-order rotor-speed
motors, rotor drag and frame aerodynamics, integrated by scipy's ``solve_ivp``) through the
paper's input contract: the input ``u = [u1 u2 u3 u4]`` is sent as RotorPy's ``cmd_ctbm``,
collective thrust ``u1`` (N) and body moments ``[l u2, l u3, u4]`` (N·m), which RotorPy
allocates to rotor speeds with its own geometry, clipping and lag. ``cmd_ctbr`` (thrust and
body rates, RotorPy's proportional rate loop) and ``cmd_ctatt`` (thrust and attitude,
RotorPy's attitude PD) are also offered. States come back in the paper's convention
(:meth:`RotorPyPlant.state12`) or as RotorPy's own dict (:meth:`RotorPyPlant.raw_state`).

RotorPy's ``Multirotor`` has no external force or torque input (3.0.0 has no ``ext_force`` /
``ext_torque``), so the disturbance is added by a subclass that extends its state derivative:
a world force ``−d[:3]`` and a body torque ``−d[3:]``, as in the paper model, interpolated
quadratically through the disturbance at the start, middle and end of each plant step. The
subclass also sets gravity (RotorPy hard-codes 9.81 m/s²) so that the vehicle falls as the
controller's model does. Both rely on ``Multirotor._s_dot_fn(t, s, cmd_rotor_speeds)``, a
private method of the pinned version. RotorPy's wind (which acts only through its
aerodynamics) and ground contact are left off.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadilc._validate import array_shape, finite, positive, positive_int
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rigid_body import (
    ROTORPY_GRAVITY,
    Layout,
    RigidBodyParams,
    paper_state_to_rigid,
    rigid_state_to_paper,
)
from quadilc.references.base import Reference

ROTORPY_VERSION = "3.0.0"

#: Attitude PD gains (roll, pitch, yaw; 1/s² and 1/s) of RotorPy's SE3Control for the paper's
#: vehicle. RotorPy's scalar defaults (310, 57) ask this vehicle for yaw moments far beyond
#: its yaw authority (k = 0.016 m, I_z = 0.083 kg m²: about 1.5 rad/s² at hover); RotorPy
#: clips each rotor on its own, so the saturated yaw takes roll and pitch with it and the
#: vehicle leaves the lemniscate (over 10 m 3-D RMSE in 20 s, measured). Roll and pitch keep
#: RotorPy's gains; yaw is critically damped at 20 1/s² (0.131 m on the same run).
PAPER_KP_ATT = (310.0, 310.0, 20.0)
PAPER_KD_ATT = (57.0, 57.0, 2.0 * math.sqrt(20.0))


def rotorpy_available() -> bool:
    """True when RotorPy can be imported."""
    try:
        import rotorpy.vehicles.multirotor  # noqa: F401
    except ImportError:
        return False
    return True


def _require_rotorpy() -> None:
    if not rotorpy_available():
        raise ImportError("rotorpy: not installed; pip install 'quadilc[rotorpy]'")


@functools.cache
def _disturbed_multirotor() -> type:
    """RotorPy's ``Multirotor`` with gravity set and an external wrench (see module doc)."""
    _require_rotorpy()
    from rotorpy.vehicles.multirotor import Multirotor

    class DisturbedMultirotor(Multirotor):  # type: ignore[misc]
        def __init__(self, quad_params: Mapping[str, Any], gravity: float, **kwargs: Any):
            super().__init__(quad_params, **kwargs)
            self.g = gravity
            self.weight = np.array([0.0, 0.0, -self.mass * gravity])
            #: disturbance at half-step times (2 n + 1, 6) over the current period, or None
            self.wrench_samples: np.ndarray | None = None
            self.wrench_dt = 1.0  # plant step, s
            self.wrench_first_step = 0  # index of the plant step the ODE's t = 0 starts

        def _s_dot_fn(self, t: float, s: np.ndarray, cmd_rotor_speeds: np.ndarray
                      ) -> np.ndarray:
            s_dot = super()._s_dot_fn(t, s, cmd_rotor_speeds)
            w = self.wrench_samples
            if w is None:
                return s_dot
            steps = (w.shape[0] - 1) // 2
            pos = t / self.wrench_dt
            j = min(max(int(pos), 0), steps - 1 - self.wrench_first_step)
            tau = pos - j
            j += self.wrench_first_step
            # quadratic through the step's start, middle and end samples
            d = (w[2 * j] * (2.0 * tau - 1.0) * (tau - 1.0)
                 + w[2 * j + 1] * 4.0 * tau * (1.0 - tau)
                 + w[2 * j + 2] * tau * (2.0 * tau - 1.0))
            s_dot[3:6] -= d[:3] / self.mass
            s_dot[10:13] -= self.inv_inertia @ d[3:]
            return s_dot

    return DisturbedMultirotor


class RotorPyPlant:
    """RotorPy's ``Multirotor`` driven through the paper's input contract.

    Args:
        vehicle: a :class:`RigidBodyParams` (converted with ``to_rotorpy()``) or a RotorPy
            vehicle-file dictionary (``rotorpy.vehicles.*_params.quad_params``).
        aero: RotorPy's aerodynamics (rotor drag, inflow, translational lift, frame drag).
        input_arm_length: l of the contract (moments ``[l u2, l u3, u4]``), m; defaults to
            the vehicle's (a dictionary: the largest hub distance).
        gravity: m/s²; defaults to the :class:`RigidBodyParams`' (a dictionary: RotorPy's
            9.81).
        integrator_kwargs: passed to ``scipy.integrate.solve_ivp`` for each plant step;
            ``None`` keeps RotorPy's default (RK45, scipy's default tolerances).
    """

    def __init__(self, vehicle: RigidBodyParams | Mapping[str, Any], *, aero: bool = True,
                 input_arm_length: float | None = None, gravity: float | None = None,
                 integrator_kwargs: Mapping[str, Any] | None = None):
        _require_rotorpy()
        if isinstance(vehicle, RigidBodyParams):
            quad_params = vehicle.to_rotorpy()
            arm = vehicle.input_arm_length if input_arm_length is None else input_arm_length
            g = vehicle.gravity if gravity is None else gravity
        else:
            quad_params = dict(vehicle)
            rb = RigidBodyParams.from_rotorpy(quad_params, input_arm_length=input_arm_length)
            arm = rb.input_arm_length
            g = ROTORPY_GRAVITY if gravity is None else gravity
        #: The vehicle as this module models it (for conversions and hover speeds).
        self.params = RigidBodyParams.from_rotorpy(quad_params, input_arm_length=arm,
                                                   gravity=positive("gravity", g))
        self.quad_params = quad_params
        self.aero = bool(aero)
        self.vehicle = _disturbed_multirotor()(
            quad_params, self.params.gravity, control_abstraction="cmd_ctbm", aero=self.aero,
            integrator_kwargs=None if integrator_kwargs is None else dict(integrator_kwargs))
        self._state: dict[str, np.ndarray] | None = None
        self._psi = 0.0
        self._time = 0.0

    @classmethod
    def paper(cls, thrust_to_weight: float = 2.5, *, motor_time_constant: float = 0.03,
              layout: Layout = "plus", rotor_speed_max: float = 1000.0, aero: bool = True,
              kp_att: float | tuple[float, float, float] = PAPER_KP_ATT,
              kd_att: float | tuple[float, float, float] = PAPER_KD_ATT,
              integrator_kwargs: Mapping[str, Any] | None = None) -> RotorPyPlant:
        """The paper's vehicle (:meth:`QuadrotorParams.paper`) on RotorPy.

        Built by :meth:`RigidBodyParams.from_quadrotor` (rotor force limits as the paper
        preset's; aerodynamic coefficients scaled from RotorPy's Hummingbird), with a
        ``motor_time_constant`` s rotor-speed lag (30 ms is typical; RotorPy's own vehicles
        use 5 to 72 ms) and the paper's g = 9.8 m/s². ``kp_att``/``kd_att`` are RotorPy's
        attitude PD gains (SE3Control, ``cmd_ctatt``); see :data:`PAPER_KP_ATT`.
        """
        rb = RigidBodyParams.from_quadrotor(
            QuadrotorParams.paper(thrust_to_weight), layout=layout,
            rotor_speed_max=rotor_speed_max, motor_time_constant=motor_time_constant)
        return cls(rb.to_rotorpy(kp_att=kp_att, kd_att=kd_att), aero=aero,
                   input_arm_length=rb.input_arm_length, gravity=rb.gravity,
                   integrator_kwargs=integrator_kwargs)

    # ------------------------------------------------------------------ state
    def reset(self, state12: np.ndarray, t: float = 0.0,
              rotor_speeds: np.ndarray | None = None,
              rotor_forces: np.ndarray | None = None) -> None:
        """Place the vehicle at the paper 12-state ``state12`` at time ``t`` (s).

        The rotors spin at ``rotor_speeds`` (4,) rad/s, or at the speeds that give
        ``rotor_forces`` (4,) N (``k_η Ω² = f``: what the compiled plants start from), or
        else at the level-hover speed.
        """
        if rotor_speeds is not None and rotor_forces is not None:
            raise ValueError("rotor_forces: give rotor_speeds or rotor_forces, not both")
        if rotor_forces is not None:
            f = array_shape("rotor_forces", rotor_forces, (4,)).reshape(4)
            if not np.all(np.isfinite(f)) or np.any(f < 0.0):
                raise ValueError(f"rotor_forces: expected four finite forces >= 0 N, got "
                                 f"{f.tolist()}")
            rotor_speeds = np.sqrt(f / self.params.thrust_coefficient)
        w = (np.full(4, self.params.hover_rotor_speed) if rotor_speeds is None
             else array_shape("rotor_speeds", rotor_speeds, (4,)).reshape(4))
        x = paper_state_to_rigid(state12, w)
        self._state = {"x": x[0:3].copy(), "v": x[3:6].copy(), "q": x[6:10].copy(),
                       "w": x[10:13].copy(), "wind": np.zeros(3),
                       "rotor_speeds": x[13:17].copy()}
        self._psi = float(np.asarray(state12, dtype=float)[5])
        self._time = finite("t", t)

    def _current(self) -> dict[str, np.ndarray]:
        if self._state is None:
            raise RuntimeError("RotorPyPlant: call reset(state12) before flying")
        return self._state

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return self._time

    def rigid_state(self) -> np.ndarray:
        """The state in :mod:`quadilc.plant.rigid_body`'s layout (17,)."""
        s = self._current()
        return np.concatenate([s["x"], s["v"], s["q"], s["w"], s["rotor_speeds"]])

    def state12(self) -> np.ndarray:
        """The paper's 12-state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (Euler-angle rates), ψ kept
        continuous across calls."""
        x12 = rigid_state_to_paper(self.rigid_state(), self._psi)
        self._psi = float(x12[5])
        return x12

    def body_rates(self) -> np.ndarray:
        """The gyro: body rates [p q r], rad/s, body axes (3,)."""
        return self._current()["w"].copy()

    def raw_state(self) -> dict[str, np.ndarray]:
        """A copy of RotorPy's state dict (``x``, ``v``, ``q`` [i j k w], ``w``, ``wind``,
        ``rotor_speeds``)."""
        return {k: v.copy() for k, v in self._current().items()}

    def applied_input(self) -> np.ndarray:
        """The paper's input (4,) the rotors produce now (thrust and reaction moments)."""
        w = self._current()["rotor_speeds"]
        return self.params.input_mixer @ (self.params.thrust_coefficient * w * w)

    # ------------------------------------------------------------------ flying
    def advance(self, u: np.ndarray, d_half: np.ndarray | None = None, dt: float = 0.001,
                n_sub: int = 10) -> np.ndarray:
        """Hold the paper input ``u`` (4,) for ``n_sub`` plant steps of ``dt`` s (``cmd_ctbm``).

        ``d_half`` (2 n_sub + 1, 6): the disturbance at half-step times (zero if ``None``).
        Returns the input the rotors applied at the start of the period (4,).
        """
        uu = array_shape("u", u, (4,)).reshape(4)
        if not np.all(np.isfinite(uu)):
            raise ValueError(f"u: must be finite, got {uu.tolist()}")
        l_arm = self.params.input_arm_length
        control = {"cmd_thrust": float(uu[0]),
                   "cmd_moment": np.array([l_arm * uu[1], l_arm * uu[2], uu[3]])}
        return self._fly("cmd_ctbm", control, d_half, dt, n_sub)

    def advance_ctbr(self, thrust: float, rates: np.ndarray, d_half: np.ndarray | None = None,
                     dt: float = 0.001, n_sub: int = 10) -> np.ndarray:
        """Hold collective ``thrust`` (N) and body-rate command ``rates`` (3,) rad/s.

        RotorPy's rate loop ``M = −k_w I (ω − ω_cmd)`` runs at each plant step (``k_w`` from
        the vehicle parameters). Returns the applied paper input at the start (4,).
        """
        w = array_shape("rates", rates, (3,)).reshape(3)
        control = {"cmd_thrust": finite("thrust", thrust), "cmd_w": np.array(w)}
        return self._fly("cmd_ctbr", control, d_half, dt, n_sub)

    def advance_ctatt(self, thrust: float, quaternion: np.ndarray,
                      d_half: np.ndarray | None = None, dt: float = 0.001, n_sub: int = 10
                      ) -> np.ndarray:
        """Hold collective ``thrust`` (N) and attitude command ``quaternion`` [x y z w]
        (body to world); RotorPy's attitude PD (``kp_att``, ``kd_att``) runs at each plant
        step. Returns the applied paper input at the start (4,)."""
        q = array_shape("quaternion", quaternion, (4,)).reshape(4)
        n = float(np.linalg.norm(q))
        if not math.isfinite(n) or n < 1e-9:
            raise ValueError(f"quaternion: must be a nonzero finite quaternion, got {q.tolist()}")
        control = {"cmd_thrust": finite("thrust", thrust), "cmd_q": q / n}
        return self._fly("cmd_ctatt", control, d_half, dt, n_sub)

    def _fly(self, abstraction: str, control: dict[str, Any], d_half: np.ndarray | None,
             dt: float, n_sub: int) -> np.ndarray:
        state = self._current()
        step = positive("dt", dt)
        n = positive_int("n_sub", n_sub)
        if d_half is None:
            dh = None
        else:
            dh = np.asarray(d_half, dtype=float)
            if dh.shape != (2 * n + 1, 6):
                raise ValueError(f"d_half: expected shape {(2 * n + 1, 6)}, got {dh.shape}")
            if not np.all(np.isfinite(dh)):
                raise ValueError("d_half: must be finite")
            if not np.any(dh):
                dh = None
        applied = self.applied_input()
        veh = self.vehicle
        veh.control_abstraction = abstraction
        veh.wrench_dt = step
        veh.wrench_samples = dh
        # cmd_ctbm holds the rotor-speed command for the whole period: one solve over it is
        # the same ODE. RotorPy's rate and attitude loops recompute the command once per
        # step() call, so those run at the plant step, as an autopilot's inner loop would.
        calls, span = (1, n * step) if abstraction == "cmd_ctbm" else (n, step)
        try:
            for c in range(calls):
                veh.wrench_first_step = c
                state = veh.step(state, control, span)
                if not all(np.all(np.isfinite(v)) for v in state.values()):
                    bad = [k for k, v in state.items() if not np.all(np.isfinite(v))]
                    raise FloatingPointError(
                        f"RotorPy state: not finite in {', '.join(bad)} at t = "
                        f"{self._time + (c + 1) * span:.4f} s")
        finally:
            veh.wrench_samples = None
        self._state = state
        self._time += n * step
        return applied


class CompiledPeerPlant:
    """The compiled rigid-body plant behind :class:`RotorPyPlant`'s interface, so that
    RotorPy's SE3Control (:func:`fly_se3control`) flies the built-in higher-fidelity plant
    exactly as it flies RotorPy's (the two plants agree to integration error, docs/plants.md).

    Args:
        params: the vehicle (:class:`RigidBodyParams`).
        kp_att, kd_att: SE3Control's attitude gains written into :attr:`quad_params`
            (see :data:`PAPER_KP_ATT`).
    """

    def __init__(self, params: RigidBodyParams,
                 kp_att: float | tuple[float, float, float] = PAPER_KP_ATT,
                 kd_att: float | tuple[float, float, float] = PAPER_KD_ATT):
        from quadilc.plant.rigid_body import RigidBodyQuadrotor

        self.params = params
        self.quad_params = params.to_rotorpy(kp_att=kp_att, kd_att=kd_att)
        self._plant = RigidBodyQuadrotor(params)
        self._x: np.ndarray | None = None
        self._psi = 0.0

    def _current(self) -> np.ndarray:
        if self._x is None:
            raise RuntimeError("CompiledPeerPlant: call reset(state12) before flying")
        return self._x

    def reset(self, state12: np.ndarray, t: float = 0.0,
              rotor_speeds: np.ndarray | None = None) -> None:
        """Place the vehicle at the paper 12-state (rotors at hover speed by default)."""
        self._x = self._plant.from_paper_state(state12, rotor_speeds)
        self._psi = float(np.asarray(state12, dtype=float)[5])

    def state12(self) -> np.ndarray:
        """The paper 12-state, ψ kept continuous across calls."""
        x12 = rigid_state_to_paper(self._current(), self._psi)
        self._psi = float(x12[5])
        return x12

    def raw_state(self) -> dict[str, np.ndarray]:
        """The state as RotorPy's dict (what SE3Control reads)."""
        x = self._current()
        return {"x": x[0:3].copy(), "v": x[3:6].copy(), "q": x[6:10].copy(),
                "w": x[10:13].copy(), "wind": np.zeros(3), "rotor_speeds": x[13:17].copy()}

    def advance(self, u: np.ndarray, d_half: np.ndarray | None = None, dt: float = 0.001,
                n_sub: int = 10) -> np.ndarray:
        """Hold the paper input ``u`` (4,) for ``n_sub`` RK4 steps of ``dt`` s; the applied
        input at the start (4,)."""
        self._x, applied = self._plant.advance(self._current(), u, dt, n_sub, d_half)
        return applied


# ---------------------------------------------------------------------- peer baseline
class _FlatOutputs:
    """A quadilc :class:`Reference` as RotorPy's trajectory interface (``update(t)``)."""

    def __init__(self, reference: Reference):
        self.reference = reference

    def update(self, t: float) -> dict[str, Any]:
        f = self.reference.evaluate(t)
        return {"x": f.position[0], "x_dot": f.velocity[0], "x_ddot": f.acceleration[0],
                "x_dddot": f.jerk[0], "x_ddddot": f.snap[0], "yaw": float(f.yaw[0]),
                "yaw_dot": float(f.yaw_rate[0]), "yaw_ddot": float(f.yaw_acceleration[0])}


@dataclass(frozen=True)
class SE3Gains:
    """Overrides of SE3Control's gains, each ``None`` (keep RotorPy's) or three per-axis values.

    Attributes:
        kp_pos, kd_pos: position PD, world x y z, 1/s² and 1/s.
        kp_att, kd_att: attitude PD, body roll pitch yaw, 1/s² and 1/s.
    """

    kp_pos: tuple[float, float, float] | None = None
    kd_pos: tuple[float, float, float] | None = None
    kp_att: tuple[float, float, float] | None = None
    kd_att: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("kp_pos", "kd_pos", "kp_att", "kd_att"):
            value = getattr(self, name)
            if value is not None:
                arr = np.asarray(value, dtype=float)
                if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
                    raise ValueError(f"{name}: expected three gains >= 0, got {value!r}")
                object.__setattr__(self, name, tuple(map(float, arr)))


@dataclass(frozen=True, eq=False)
class PeerFlight:
    """A flight of RotorPy's SE3Control on a :class:`RotorPyPlant`.

    Attributes:
        times: control instants, s, (N + 1,).
        states: paper 12-states at those instants, (N + 1, 12).
        reference: desired position, m, (N + 1, 3).
        rmse_3d: root-mean-square Euclidean position error over the N + 1 samples, m (as
            ``TrialResult.rmse_3d``).
    """

    times: np.ndarray
    states: np.ndarray
    reference: np.ndarray
    rmse_3d: float


def fly_se3control(plant: RotorPyPlant | CompiledPeerPlant, reference: Reference,
                   start: np.ndarray, *,
                   duration: float, control_period: float = 0.01, plant_substeps: int = 10,
                   start_rotor_speeds: np.ndarray | None = None,
                   disturbance: np.ndarray | None = None,
                   gains: SE3Gains | None = None) -> PeerFlight:
    """Fly RotorPy's own ``SE3Control`` (Lee et al. 2010) on ``plant`` along ``reference``.

    The peer baseline for "controller vs SE3Control, same run": give the same vehicle,
    ``start`` (paper 12-state, (12,)), rotor speeds, ``duration`` (s), control period (s),
    plant sub-steps and ``disturbance`` (half-step samples, (2 N S + 1, 6)) the compared
    controller flew. SE3Control reads the true state each period and commands thrust and
    body moments (``cmd_ctbm``) with its default gains (attitude gains from the vehicle's
    ``kp_att``/``kd_att``); its gravity is set to the plant's.
    """
    _require_rotorpy()
    from rotorpy.controllers.quadrotor_control import SE3Control

    period = positive("control_period", control_period)
    n_sub = positive_int("plant_substeps", plant_substeps)
    steps = int(round(positive("duration", duration) / period))
    if abs(steps * period - duration) > 1e-9 * max(1.0, duration):
        raise ValueError(f"duration: {duration} s is not a whole number of control periods "
                         f"({period} s)")
    dist = None
    if disturbance is not None:
        dist = np.asarray(disturbance, dtype=float)
        if dist.shape != (2 * steps * n_sub + 1, 6):
            raise ValueError(f"disturbance: expected shape {(2 * steps * n_sub + 1, 6)}, "
                             f"got {dist.shape}")
    controller = SE3Control(plant.quad_params)
    controller.g = plant.params.gravity
    if gains is not None:
        for name in ("kp_pos", "kd_pos", "kp_att", "kd_att"):
            value = getattr(gains, name)
            if value is not None:
                setattr(controller, name, np.asarray(value, dtype=float))
    flat = _FlatOutputs(reference)
    l_arm = plant.params.input_arm_length
    plant.reset(start, 0.0, start_rotor_speeds)
    times = np.arange(steps + 1) * period
    states = np.empty((steps + 1, 12))
    states[0] = plant.state12()
    for k in range(steps):
        cmd = controller.update(times[k], plant.raw_state(), flat.update(times[k]))
        m = np.asarray(cmd["cmd_moment"], dtype=float)
        u = np.array([float(cmd["cmd_thrust"]), m[0] / l_arm, m[1] / l_arm, m[2]])
        d = None if dist is None else dist[2 * k * n_sub: 2 * (k + 1) * n_sub + 1]
        plant.advance(u, d, period / n_sub, n_sub)
        states[k + 1] = plant.state12()
    ref = reference.evaluate(times).position
    err = states[:, :3] - ref
    rmse = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return PeerFlight(times=times, states=states, reference=ref, rmse_3d=rmse)
