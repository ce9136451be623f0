"""Feedback controllers with a compiled core: the cascade (MPC, PID, sliding mode) and others.

One Python class, :class:`FeedbackController`, follows the contract for every compiled
feedback law; what differs between laws is a *settings* object that builds the law's kernel
bundle (:class:`FeedbackLaw`). The cascade's settings are :class:`CascadeSettings`; the
geometric SE(3) controller's are in :mod:`quadilc.control.se3`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from quadilc._dispatch import entry_point
from quadilc._validate import positive, whole_periods
from quadilc.control.bandwidth import bandwidth_scale, brake_gains, scaled_law
from quadilc.control.base import (
    COMPUTE_DOC,
    CompiledFlight,
    ControlDiagnostics,
    KernelSpec,
    TrialClock,
    measured_state,
    step_controller,
)
from quadilc.control.cascade import (
    CARRIED_STATE,
    CASCADE_WORK,
    CONTROLLER_STATE_SIZE,
    OUTPUTS,
    CascadeData,
)
from quadilc.control.loop_laws import LoopLaw, periods_in
from quadilc.control.mpc import UNBOUNDED
from quadilc.control.tables import ReferenceTables, tabulate
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference


class FeedbackLaw(Protocol):
    """Settings of a compiled feedback law: what :class:`FeedbackController` needs."""

    def lookahead(self, control_period: float) -> int:
        """Control periods of reference the law reads beyond the current one."""
        ...

    def build(self, model: QuadrotorParams, tables: ReferenceTables,
              control_period: float) -> CompiledLaw:
        """The law's kernel bundle and state layout for ``model`` and ``tables``."""
        ...


@dataclass(frozen=True)
class CompiledLaw:
    """A built feedback law.

    Attributes:
        bundle: kernel bundle with a registered ``controller_step``.
        state_size: length C of the controller state.
        carried: indices of the state entries that carry over between steps (the learning
            layer linearizes through them).
        feedforward_size: F, length of the feedforward input of each step.
    """

    bundle: object
    state_size: int
    carried: np.ndarray
    feedforward_size: int


@dataclass(frozen=True)
class CascadeSettings:
    """The two loops of a cascade and the limits they respect.

    Attributes:
        position: law of the x, y, z loop (input: thrust acceleration, m/s²).
        attitude: law of the φ, θ, ψ loop (input: angular acceleration, rad/s²).
        position_period, attitude_period: how often each loop recomputes its command, s
            (multiples of the control period; the command is held in between). An MPC's own
            ``period`` is the step of its prediction model, which may be longer.
        max_tilt: bound on the desired roll and pitch of a vehicle whose rotors are bounded,
            rad (without rotor limits only ``tilt_guard`` bounds the tilt).
        tilt_guard: bound on the tilt of the commanded body z axis from the vertical, rad,
            short of the π/2 where Z-Y-X angles are singular: the vertical part of the
            commanded force is held (smoothly) at ≥ |horizontal part| · cot(tilt_guard), so
            the command never reaches it, whatever the actuators (docs/paper-scenario.md).
        dynamic_authority: the attitude loop's limits follow the authority the rotors have at
            the commanded thrust (the same fractions), instead of the authority at hover.
        moment_feedforward: a 6-channel feedforward (position loop's acceleration, then the
            attitude loop's angular acceleration after its limits), for learners that must
            reach the moments where the attitude loop's authority limits.
        adapt_bandwidth: scale both loops' bandwidths to the actuators the model gives
            (:mod:`quadilc.control.bandwidth`; scale 1 for the bounded presets).
        attitude_authority: fraction of the roll/pitch angular acceleration the rotors can
            give at hover that the attitude loop may ask for (the rest is margin).
        yaw_authority: the same for yaw, whose authority (rotor drag) is far smaller.
        output: "moments" (the paper's input), or setpoints for an autopilot's inner loop:
            "rates" (thrust, body rates) or "attitude" (thrust, Z-Y-X angles).
        rate_gain: proportional attitude gain making the body-rate setpoints, 1/s.
        max_rate: bound on the body-rate setpoints, rad/s.
        invert_at_measured_yaw: invert the thrust direction into roll and pitch at the
            measured yaw rather than the reference's (the default: the roll and pitch
            loops act about the heading the vehicle has, so a yaw error the allocation's
            priority left would otherwise turn the thrust away from the command;
            docs/paper-scenario.md).
        yaw_budget_time: with body-rate setpoints, keep the yaw-rate setpoint within the
            yaw acceleration the rotors can give (``yaw_authority``) times this time (s) of
            the measured yaw rate (0: no bound); see the cascade's ``_rate_budget``.
            0.1 s is about the time constant of common autopilots' rate loops (P gains near
            10 1/s), so the yaw moment they ask for stays near the rotors' yaw authority.
        tilt_budget_time: with body-rate setpoints, keep the roll- and pitch-rate setpoints
            within the angular acceleration the attitude loop may ask for
            (``attitude_authority``) times this time (s) of the measured body rates (0: no
            bound). An autopilot's proportional rate loop (gain k) asks for ``k I e`` for a
            rate error e: with e bounded by ``α τ`` and τ near 1/k it asks for no more than
            the authority α, so a loop that clips each rotor on its own (RotorPy's
            ``cmd_ctbr``) keeps its collective thrust (docs/plants.md: 0.05 s, 0.1 s, 0.15 s
            gave 41.6, 14.0, 22.6 mm at trial 5 on RotorPy's 10 s lemniscate).
        attitude_lead: with attitude setpoints, the lag (s) of the autopilot's attitude
            loop that the setpoints lead by (the reference's attitude rate times it). 0.15 s:
            common autopilots' attitude P gains are 5 to 7 1/s (PX4's default 6.5); on the
            simulated autopilot (5 1/s) leads of 0.1 to 0.3 s all learn monotonically.
        drag: body-frame linear drag of the vehicle per unit mass, (d_x, d_y, d_z), 1/s,
            compensated as feedforward (zeros: none; :func:`drag_from_vehicle` reads it from
            a rigid-body vehicle description).
    """

    position: LoopLaw
    attitude: LoopLaw
    position_period: float = 0.01
    attitude_period: float = 0.01
    max_tilt: float = 0.6
    tilt_guard: float = math.radians(86.0)
    adapt_bandwidth: bool = True
    moment_feedforward: bool = False
    dynamic_authority: bool = False
    attitude_authority: float = 0.8
    yaw_authority: float = 0.5
    output: str = "moments"
    rate_gain: float = 5.0
    max_rate: float = 3.0
    drag: tuple[float, float, float] = (0.0, 0.0, 0.0)
    invert_at_measured_yaw: bool = True
    yaw_budget_time: float = 0.1
    attitude_lead: float = 0.15
    tilt_budget_time: float = 0.1

    def __post_init__(self) -> None:
        drag = np.asarray(self.drag, dtype=float)
        if drag.shape != (3,) or not np.all(np.isfinite(drag)) or np.any(drag < 0.0):
            raise ValueError(f"drag: expected three finite values >= 0, got {self.drag!r}")
        object.__setattr__(self, "drag", tuple(map(float, drag)))
        if self.output not in OUTPUTS:
            raise ValueError(f"output: expected one of {', '.join(OUTPUTS)}, "
                             f"got {self.output!r}")
        positive("rate_gain", self.rate_gain)
        for name in ("yaw_budget_time", "tilt_budget_time", "attitude_lead"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
        if self.moment_feedforward and self.output != "moments":
            raise ValueError("moment_feedforward: needs output 'moments' (the setpoint outputs "
                             "leave the moments to an inner loop)")
        positive("max_rate", self.max_rate)
        for name in ("position", "attitude"):
            law = getattr(self, name)
            if not (callable(getattr(law, "bundle", None))
                    and callable(getattr(law, "lookahead", None))):
                raise ValueError(f"{name}: expected loop-law settings (MPC, PID, SMC, ...)")
        positive("position_period", self.position_period)
        positive("attitude_period", self.attitude_period)
        t = positive("max_tilt", self.max_tilt)
        if t >= 0.5 * math.pi:
            raise ValueError(f"max_tilt: must be < pi/2, got {t}")
        guard = positive("tilt_guard", self.tilt_guard)
        if guard >= 0.5 * math.pi:
            raise ValueError(f"tilt_guard: must be < pi/2, got {guard}")
        for name in ("attitude_authority", "yaw_authority"):
            v = positive(name, getattr(self, name))
            if v > 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {v}")

    def lookahead(self, control_period: float) -> int:
        return max(_named("position", self.position.lookahead, control_period),
                   _named("attitude", self.attitude.lookahead, control_period)) + 1

    def build(self, model: QuadrotorParams, tables: ReferenceTables,
              control_period: float) -> CompiledLaw:
        periods_in("position_period", self.position_period, control_period)
        periods_in("attitude_period", self.attitude_period, control_period)
        pos_lim, att_lim = command_limits(model, self)
        position, attitude = self.loop_laws(model, control_period)
        tilt = min(self.max_tilt if model.has_rotor_limits else 0.5 * math.pi,
                   self.tilt_guard)
        bundle = CascadeData(
            _named("position", position.bundle, control_period, self.position_period),
            _named("attitude", attitude.bundle, control_period, self.attitude_period),
            float(model.mass), float(model.gravity), float(model.Ix), float(model.Iy),
            float(model.Iz), float(model.arm_length), float(model.yaw_moment_coefficient),
            float(model.min_rotor_thrust), float(model.max_rotor_thrust),
            float(tilt), pos_lim, att_lim, tables, OUTPUTS[self.output],
            float(self.rate_gain), float(self.max_rate),
            float(1.0 / math.tan(self.tilt_guard)), 0.5 * (self.tilt_guard + 0.5 * math.pi),
            brake_gains(model, control_period, self.attitude_authority
                        if self.adapt_bandwidth else None),
            bool(self.moment_feedforward),
            (float(self.attitude_authority), float(self.yaw_authority))
            if self.dynamic_authority and model.has_rotor_limits else (0.0, 0.0),
            np.array(self.drag), bool(self.invert_at_measured_yaw),
            float(att_lim[2, 1] * self.yaw_budget_time) if self.yaw_budget_time > 0.0
            else math.inf, float(self.attitude_lead),
            float(self.tilt_budget_time) if self.tilt_budget_time > 0.0 else math.inf,
            np.zeros(CASCADE_WORK))
        return CompiledLaw(bundle, CONTROLLER_STATE_SIZE, CARRIED_STATE,
                           6 if self.moment_feedforward else 3)


    def loop_laws(self, model: QuadrotorParams, control_period: float
                  ) -> tuple[LoopLaw, LoopLaw]:
        """The position and attitude laws as flown with ``model``'s actuators: both scaled by
        :func:`~quadilc.control.bandwidth.bandwidth_scale` when ``adapt_bandwidth``."""
        if not self.adapt_bandwidth:
            return self.position, self.attitude
        s = bandwidth_scale(model, control_period, self.attitude_authority)
        return (scaled_law(self.position, s, control_period),
                scaled_law(self.attitude, s, control_period))


    def command_scale(self, model: QuadrotorParams, control_period: float) -> float:
        """How much larger than nominal the loops' commands may be with ``model``'s
        actuators: s² for the bandwidth scale s (accelerations scale as time squared); 1
        without ``adapt_bandwidth``. Bounds stated for the nominal loops (a learning
        controller's feedforward bound) scale by it."""
        if not self.adapt_bandwidth:
            return 1.0
        return bandwidth_scale(model, control_period, self.attitude_authority) ** 2


def _named(name: str, build: Callable[..., Any], *args: Any) -> Any:
    """``build(*args)`` with a ValueError's field prefixed by the loop's ``name``."""
    try:
        return build(*args)
    except ValueError as exc:
        raise ValueError(f"{name}.{exc}") from None


class FeedbackController:
    """A compiled feedback law following the :class:`~quadilc.control.base.Controller`
    contract, and :class:`~quadilc.control.base.CompiledController` for the compiled loop.

    Args:
        reference: what to track (tabulated once on the control grid).
        model: the controller's model of the vehicle (may differ from the true plant).
        settings: the law (e.g. :class:`CascadeSettings`).
        control_period: s.
        name: registry name, reported in results.
        duration: trial length, s; ``compute`` accepts times in [0, duration).
    """

    def __init__(self, reference: Reference, model: QuadrotorParams, settings: FeedbackLaw,
                 control_period: float = 0.01, name: str = "feedback",
                 duration: float = 20.0):
        self.name = name
        self.reference = reference
        self.model = model
        self.settings = settings
        self.control_period = positive("control_period", control_period)
        self.steps = whole_periods(duration, control_period)
        if self.steps < 1:
            raise ValueError(f"duration: {duration} s is shorter than one control period")
        rows = self.steps + settings.lookahead(control_period) + 1
        self.tables = tabulate(reference, model, control_period, rows)
        built = settings.build(model, self.tables, control_period)
        self.bundle = built.bundle
        self.carried_state = built.carried
        self.feedforward_size = built.feedforward_size
        self._state_size = built.state_size
        self._zero_ff = np.zeros(self.feedforward_size)
        self._entry: Callable[..., Any] | None = None
        self._entry_bundle: object = None
        self._clock = TrialClock(control_period, self.steps)
        self._state = self.new_state()
        self._diag = ControlDiagnostics()

    def new_state(self) -> np.ndarray:
        """A fresh per-trial controller state (flat float array)."""
        return np.zeros(self._state_size)

    # ---- the Controller contract
    def begin_trial(self) -> None:
        """Start a trial: the controller state (estimates, integrators, the QPs' warm
        starts) and the diagnostics cleared, the trial clock at 0."""
        self._state = self.new_state()
        self._diag = ControlDiagnostics()
        self._clock.begin()

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        return self.compute_with_feedforward(t, state, None)

    def compute_with_feedforward(self, t: float, state: np.ndarray,
                                 feedforward: np.ndarray | None) -> np.ndarray:
        """:meth:`compute` with a feedforward input (F,) (m/s² for the cascade)."""
        # the arguments first: a call refused for its state does not use up its period
        meas = np.ascontiguousarray(measured_state(state))
        if feedforward is None:
            ff = self._zero_ff
        else:
            ff = np.ascontiguousarray(feedforward, dtype=float)
            if ff.shape != (self.feedforward_size,):
                raise ValueError(f"feedforward: expected shape ({self.feedforward_size},), "
                                 f"got {ff.shape}")
        k = self._clock.period(t)
        u = np.empty(4)
        flags = self._step(meas, ff)(self.bundle, k, meas, self._state, ff, u)
        self._diag.count(int(flags))
        return u

    def _step(self, meas: np.ndarray, ff: np.ndarray) -> Callable[..., Any]:
        """The compiled step for these arguments: its entry point when every argument has
        the types it was compiled for, else the dispatcher.

        numba's dispatcher types every argument at every call; for a cascade bundle (about
        fifty arrays in nested tuples) that alone took ~9 µs of a ~20 µs ``compute``. The
        entry point skips it but trusts the types blindly, hence the exact checks.
        """
        cs = self._state
        if not all(a.flags.writeable and a.flags.aligned and a.flags.c_contiguous
                   and a.dtype == np.float64 and a.ndim == 1 for a in (meas, ff, cs)):
            return step_controller
        if self._entry is None or self._entry_bundle is not self.bundle:
            self._entry = entry_point(step_controller, self.bundle, 0, meas, cs, ff, np.empty(4))
            self._entry_bundle = self.bundle
        return self._entry

    def end_trial(self) -> None:
        """Close the trial (once per trial; ``compute`` is refused until the next
        ``begin_trial``)."""
        self._clock.end()

    @property
    def diagnostics(self) -> ControlDiagnostics:
        """Counts of the trial in progress or just ended (QP failures, saturations,
        non-finite measurements)."""
        return self._diag

    @property
    def state(self) -> np.ndarray:
        """The per-trial controller state (read-only view for logging)."""
        return self._state

    # ---- the compiled loop
    def kernel_spec(self) -> KernelSpec:
        return KernelSpec(self.bundle, self._state,
                          np.zeros((self.steps, self.feedforward_size)))

    def absorb(self, flight: CompiledFlight) -> None:
        self._diag.count_all(flight.flags)  # a Python loop over 2,000 flags took ~3 ms


FeedbackController.compute.__doc__ = COMPUTE_DOC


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


def drag_from_vehicle(vehicle: Any) -> tuple[float, float, float]:
    """Body-frame linear drag per unit mass (d_x, d_y, d_z), 1/s, of a vehicle description.

    For a rigid-body description (:class:`~quadilc.plant.rigid_body.RigidBodyParams`, which
    RotorPy's vehicle files convert to): the rotor drag ``−Ω_i diag(k_d, k_d, k_z) v`` of
    all four rotors at hover speed, ``4 Ω_hover (k_d, k_d, k_z) / m`` (the linear model of
    Faessler, Franchi & Scaramuzza 2018). A description without drag coefficients (the paper
    model) gives zeros.
    """
    k_d = float(getattr(vehicle, "rotor_drag_coefficient", 0.0))
    k_z = float(getattr(vehicle, "induced_inflow_coefficient", 0.0))
    if k_d == 0.0 and k_z == 0.0:
        return (0.0, 0.0, 0.0)
    scale = 4.0 * float(vehicle.hover_rotor_speed) / float(vehicle.mass)
    return (scale * k_d, scale * k_d, scale * k_z)
