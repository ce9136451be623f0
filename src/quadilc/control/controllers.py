"""Feedback controllers built on the compiled cascade: MPC (the paper's), PID, sliding mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadilc._validate import finite, positive
from quadilc.control.base import ControlDiagnostics
from quadilc.control.cascade import (
    CONTROLLER_STATE_SIZE,
    FLAG_BAD_MEASUREMENT,
    FLAG_QP_FAILED,
    FLAG_SATURATED,
    LAW_MPC,
    LAW_PID,
    LAW_SMC,
    cascade_step,
)
from quadilc.control.mpc import UNBOUNDED, AxisMPCData, MPCSettings, build_axis_mpc
from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference


@dataclass(frozen=True)
class PIDGains:
    """Per-axis PID: ``a = a_ref + kp e + ki ∫e + kd ė`` (e = reference − measured)."""

    kp: float
    kd: float
    ki: float = 0.0
    integral_limit: float = 1.0  # |∫e| bound, m s or rad s (anti-windup)

    def __post_init__(self) -> None:
        positive("kp", self.kp)
        finite("kd", self.kd)
        finite("ki", self.ki)
        positive("integral_limit", self.integral_limit)

    def as_row(self) -> np.ndarray:
        return np.array([self.kp, self.ki, self.kd, self.integral_limit, 0, 0, 1, 0], float)


@dataclass(frozen=True)
class SMCGains:
    """Sliding mode on ``s = ė + λ e``: ``a = a_ref + λ ė + K sat(s/Φ) + k_s s``.

    Attributes:
        lam: λ, 1/s (surface slope).
        gain: K, m/s² or rad/s² (switching gain, bounds the matched disturbance it rejects).
        boundary: Φ, boundary-layer width (sat instead of sign: no chattering).
        linear: k_s, 1/s, linear reaching term.
    """

    lam: float
    gain: float
    boundary: float
    linear: float = 0.0

    def __post_init__(self) -> None:
        positive("lam", self.lam)
        positive("gain", self.gain)
        positive("boundary", self.boundary)
        finite("linear", self.linear)

    def as_row(self) -> np.ndarray:
        return np.array([0, 0, 0, 1, self.lam, self.gain, self.boundary, self.linear], float)


LoopLaw = MPCSettings | PIDGains | SMCGains


@dataclass(frozen=True)
class CascadeSettings:
    """The two loops of a cascade and the limits they respect.

    Attributes:
        position: law of the x, y, z loop (input: thrust acceleration, m/s²).
        attitude: law of the φ, θ, ψ loop (input: angular acceleration, rad/s²).
        position_period, attitude_period: how often each loop recomputes its command, s
            (multiples of the control period; the command is held in between). An MPC's own
            ``period`` is the step of its prediction model, which may be longer.
        max_tilt: bound on the desired roll and pitch, rad.
        attitude_authority: fraction of the roll/pitch angular acceleration the rotors can
            give at hover that the attitude loop may ask for (the rest is margin).
        yaw_authority: the same for yaw, whose authority (rotor drag) is far smaller.
    """

    position: LoopLaw
    attitude: LoopLaw
    position_period: float = 0.01
    attitude_period: float = 0.01
    max_tilt: float = 0.6
    attitude_authority: float = 0.8
    yaw_authority: float = 0.5

    def __post_init__(self) -> None:
        for name in ("position", "attitude"):
            if not isinstance(getattr(self, name), (MPCSettings, PIDGains, SMCGains)):
                raise ValueError(f"{name}: expected MPC, PID or SMC settings")
        positive("position_period", self.position_period)
        positive("attitude_period", self.attitude_period)
        t = positive("max_tilt", self.max_tilt)
        if t >= 0.5 * math.pi:
            raise ValueError(f"max_tilt: must be < pi/2, got {t}")
        for name in ("attitude_authority", "yaw_authority"):
            v = positive(name, getattr(self, name))
            if v > 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {v}")


def _kind(law: LoopLaw) -> int:
    return LAW_MPC if isinstance(law, MPCSettings) else LAW_PID if isinstance(
        law, PIDGains) else LAW_SMC


def _periods_in(name: str, period: float, control_period: float) -> int:
    ratio = period / control_period
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"{name}: {period} s is not a multiple of the control period "
                         f"{control_period} s")
    return n


@dataclass
class _Tables:
    pos: np.ndarray  # (K, 3)
    vel: np.ndarray
    acc: np.ndarray
    att: np.ndarray  # (K, 9): nominal [φ θ ψ, rates, accelerations]


class CascadeController:
    """A feedback controller: position loop, exact inversion, attitude loop, allocation.

    Follows the :class:`~quadilc.control.base.Controller` contract and also exposes its
    functional core, :meth:`step`, where the per-trial state is an array passed in and
    updated, for learning layers that linearize or batch the closed loop.

    Args:
        reference: what to track (evaluated once on the control grid).
        model: the controller's model of the vehicle (may differ from the true plant).
        settings: the loops' laws and limits.
        control_period: s.
        name: registry name, reported in results.
        duration: s of reference tabulated up front (extended on demand).
    """

    def __init__(self, reference: Reference, model: QuadrotorParams, settings: CascadeSettings,
                 control_period: float = 0.01, name: str = "cascade",
                 duration: float = 20.0):
        self.name = name
        self.reference = reference
        self.model = model
        self.settings = settings
        self.control_period = positive("control_period", control_period)
        n_pos = _periods_in("position_period", settings.position_period, control_period)
        n_att = _periods_in("attitude_period", settings.attitude_period, control_period)
        h_pos = h_att = 1
        if isinstance(settings.position, MPCSettings):
            h_pos = _periods_in("position.period", settings.position.period, control_period)
        if isinstance(settings.attitude, MPCSettings):
            h_att = _periods_in("attitude.period", settings.attitude.period, control_period)
        self._kinds = np.array([_kind(settings.position), _kind(settings.attitude), n_pos, n_att,
                                h_pos, h_att], dtype=np.int64)
        default = MPCSettings(period=control_period)
        self._pos_mpc: AxisMPCData = build_axis_mpc(
            settings.position if isinstance(settings.position, MPCSettings) else default,
            control_period)
        self._att_mpc: AxisMPCData = build_axis_mpc(
            settings.attitude if isinstance(settings.attitude, MPCSettings) else default,
            control_period)
        self._lookahead = max(h_pos * self._pos_mpc.free.shape[0] // 2,
                              h_att * self._att_mpc.free.shape[0] // 2) + 1
        self._gains = np.zeros((2, 8))
        for row, law in enumerate((settings.position, settings.attitude)):
            if not isinstance(law, MPCSettings):
                self._gains[row] = law.as_row()
        self._model = np.array([model.mass, model.gravity, model.Ix, model.Iy, model.Iz,
                                model.arm_length, model.yaw_moment_coefficient,
                                model.min_rotor_thrust, model.max_rotor_thrust,
                                settings.max_tilt, control_period], dtype=float)
        self.position_limits, self.attitude_limits = command_limits(model, settings)
        self._tables = self._tabulate(int(round(positive("duration", duration) / control_period)))
        self._zero_ff = np.zeros(3)
        self._u = np.zeros(4)
        self._state = self.new_state()
        self._diag = ControlDiagnostics()

    # ---- functional core
    @staticmethod
    def new_state() -> np.ndarray:
        """A fresh per-trial controller state (flat float array)."""
        return np.zeros(CONTROLLER_STATE_SIZE)

    def step(self, k: int, measurement: np.ndarray, state: np.ndarray,
             feedforward: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """Input (4,) at control step ``k`` and the FLAG_* bits; ``state`` is updated in place.

        ``feedforward`` (3,) is an acceleration (m/s², world frame) added to the position
        loop's command, the learning controllers' input.
        """
        if k + self._lookahead >= self._tables.pos.shape[0]:
            self._tables = self._tabulate(2 * (k + self._lookahead))
        u = np.empty(4)
        flags = cascade_step(k, np.asarray(measurement, dtype=float), state,  # type: ignore[call-arg]
                             self._zero_ff if feedforward is None else feedforward,
                             *self.kernel_arguments(), u)
        return u, int(flags)

    def kernel_arguments(self, steps: int = 0) -> tuple:  # type: ignore[type-arg]
        """The compiled step's constant arguments (tables cover ``steps`` periods)."""
        if steps + self._lookahead >= self._tables.pos.shape[0]:
            self._tables = self._tabulate(steps + self._lookahead)
        tb = self._tables
        return (tb.pos, tb.vel, tb.acc, tb.att, self._kinds, self._model, self.position_limits,
                self.attitude_limits, self._gains, self._pos_mpc, self._att_mpc)

    # ---- the Controller contract
    def begin_trial(self) -> None:
        self._state = self.new_state()
        self._diag = ControlDiagnostics()

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        return self.compute_with_feedforward(t, state, None)

    def compute_with_feedforward(self, t: float, state: np.ndarray,
                                 feedforward: np.ndarray | None) -> np.ndarray:
        """:meth:`compute` with an extra acceleration command (3,) m/s²."""
        k = int(round(float(t) / self.control_period))
        u, flags = self.step(k, state, self._state, feedforward)
        self.record(flags)
        return u

    def record(self, flags: int) -> None:
        """Count one step's flags into the diagnostics."""
        d = self._diag
        d.steps += 1
        d.qp_failures += bool(flags & FLAG_QP_FAILED)
        d.saturated_steps += bool(flags & FLAG_SATURATED)
        d.nonfinite_measurements += bool(flags & FLAG_BAD_MEASUREMENT)

    def end_trial(self) -> None:
        """Nothing to learn."""

    @property
    def diagnostics(self) -> ControlDiagnostics:
        return self._diag

    @property
    def state(self) -> np.ndarray:
        """The per-trial controller state (read-only view for logging)."""
        return self._state

    def _tabulate(self, steps: int) -> _Tables:
        t = np.arange(steps + self._lookahead + 1) * self.control_period
        ref = self.reference.evaluate(t)
        return _Tables(np.ascontiguousarray(ref.position), np.ascontiguousarray(ref.velocity),
                       np.ascontiguousarray(ref.acceleration),
                       nominal_attitude(self.reference, t, self.model))


def nominal_attitude(reference: Reference, times: np.ndarray, model: QuadrotorParams
                     ) -> np.ndarray:
    """The reference's attitude by exact inversion (no disturbance), with its derivatives.

    Returns (len(times), 9): [φ θ ψ, φ̇ θ̇ ψ̇, φ̈ θ̈ ψ̈] (rad, rad/s, rad/s²); roll and pitch
    rates by central differences of the inversion (step 1e-4 s).
    """
    h = 1e-4
    angles = []
    for shift in (-h, 0.0, h):
        ref = reference.evaluate(times + shift)
        _, phi, theta = thrust_and_attitude(ref.acceleration, ref.yaw, model.mass, model.gravity)
        angles.append(np.stack([phi, theta], axis=1))
    lo, mid, hi = angles
    ref = reference.evaluate(times)
    out = np.empty((len(times), 9))
    out[:, 0:2] = mid
    out[:, 2] = ref.yaw
    out[:, 3:5] = (hi - lo) / (2 * h)
    out[:, 5] = ref.yaw_rate
    out[:, 6:8] = (hi - 2 * mid + lo) / (h * h)
    out[:, 8] = ref.yaw_acceleration
    return out


def command_limits(model: QuadrotorParams, s: CascadeSettings
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (3, 2) on the thrust acceleration (m/s²) and angular acceleration (rad/s²).

    With rotor limits: horizontal ``±g tan(max_tilt)``, vertical from 10 % of the weight up
    to 90 % of the full thrust tilted by ``max_tilt``; angular from the authority the rotors
    have around hover, times the settings' fractions. Without limits (the paper-literal
    model): unbounded.
    """
    if not model.has_rotor_limits:
        big = np.tile([-UNBOUNDED, UNBOUNDED], (3, 1))
        return big.copy(), big.copy()
    g = model.gravity
    a_xy = g * math.tan(s.max_tilt)
    a_up = 0.9 * 4 * model.max_rotor_thrust / model.mass * math.cos(s.max_tilt) - g
    pos = np.array([[-a_xy, a_xy], [-a_xy, a_xy], [-0.9 * g, a_up]])
    hover = model.weight / 4
    margin = min(model.max_rotor_thrust - hover, hover - model.min_rotor_thrust)
    roll = s.attitude_authority * 2 * margin * model.arm_length
    yaw = s.yaw_authority * 4 * margin * model.yaw_moment_coefficient / model.Iz
    att = np.array([[-roll / model.Ix, roll / model.Ix], [-roll / model.Iy, roll / model.Iy],
                    [-yaw, yaw]])
    return pos, att
