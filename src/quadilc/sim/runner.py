"""Fly one trial of a controller on the plant over a fixed time grid.

:func:`run_trial` builds the trial's bundles once (:func:`prepare`) and flies the closed-loop
period of :mod:`quadilc.sim.loop`: the whole trial in compiled code when the controller is
compiled (:class:`~quadilc.control.base.CompiledController`), or period by period around a
Python controller's ``compute``. Both give the same result bit for bit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from quadilc._dispatch import entry_point
from quadilc.control.base import CompiledController, CompiledFlight, Controller
from quadilc.disturbances import Disturbance, MeasurementNoise, Sum, Zero
from quadilc.disturbances.base import varies_by_trial
from quadilc.disturbances.deterministic import add_realization
from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.integrators import STATE_SIZES, plant_kernel, reset
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.trim import start_force
from quadilc.references import Reference
from quadilc.sim import loop
from quadilc.sim.autopilot import AUTOPILOT_STATE, AutopilotSettings, DirectInput
from quadilc.sim.external import ExternalPlant
from quadilc.sim.faults import ActuatorSaturation, Fault, FaultSchedule, RotorLoss, schedule
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult
from quadilc.sim.sensing import (
    ESTIMATOR_STATE,
    DirectSensor,
    Latency,
    StateEstimator,
    TrialVariation,
    new_commands,
)

InitialCondition = Literal["reference", "trim", "rest"]
#: The start modes, as a scenario file names them.
INITIAL_CONDITIONS = ("reference", "trim", "rest")


@dataclass(frozen=True)
class SafetyBounds:
    """When a trial is stopped.

    Attributes:
        max_position_error: distance from the reference, m, beyond which it has diverged.
        max_tilt: |φ| or |θ| beyond which it has diverged (flipped), rad.
        floor: altitude, m, below which it has crashed (None: no ground, as in the paper,
            whose reference goes down to z = −1 m).
        stop_distance: distance from the reference, m, at which the trial is stopped on
            purpose (safe learning: a learning controller learns from the flown part);
            None: never.
    """

    max_position_error: float = 10.0
    max_tilt: float = 0.5 * math.pi
    floor: float | None = None
    stop_distance: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_position_error", "max_tilt", "stop_distance"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, int | float) and v > 0 and math.isfinite(v)):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        if self.floor is not None and not math.isfinite(self.floor):
            raise ValueError(f"floor: must be finite, got {self.floor!r}")

    @property
    def position_limit(self) -> float:
        """The smallest distance from the reference that ends a trial, m."""
        if self.stop_distance is None:
            return self.max_position_error
        return min(self.max_position_error, self.stop_distance)

    def kernel(self) -> loop.Bounds:
        """The bounds as the compiled loop reads them."""
        return loop.Bounds(math.inf if self.stop_distance is None else float(self.stop_distance),
                           float(self.max_position_error), float(self.max_tilt),
                           -math.inf if self.floor is None else float(self.floor))


@dataclass(frozen=True)
class Scenario:
    """Everything about a flight except the controller.

    Attributes:
        params: the true plant (controllers may hold a different model of it): the paper
            model's :class:`QuadrotorParams`, another compiled plant's parameters (e.g.
            :class:`~quadilc.plant.rigid_body.RigidBodyParams`), or an
            :class:`~quadilc.sim.external.ExternalPlant` flown from Python (RotorPy).
        reference: desired position and yaw.
        disturbance: external forces and torques acting on the plant.
        grid: time grid.
        initial: "reference" starts on the reference with the position, velocity, attitude
            and angular rates consistent with it (no disturbance; on a plant with
            aerodynamics in the trim of its drag there, :mod:`quadilc.plant.trim`); "trim"
            the same, in the trim the disturbance acting at the start gives (the attitude,
            rates and thrust of the exact inversion with its force, as if the vehicle had
            been flying in it: docs/paper-scenario.md); "rest" starts at the reference's
            first point, level and still.
        noise: measurement noise added to the state the controller sees.
        bounds: divergence and crash bounds.
        faults: events within the trial (:mod:`quadilc.sim.faults`).
        latency: sensor-to-actuator delay and jitter (None: none).
        estimator: noisy sensors and a state estimator give the controller its state
            instead of the true state plus ``noise`` (None: the true state).
        variation: how trials differ from one another (initial state, the disturbance's
            clock, thrust drift); None: every trial starts alike.
        autopilot: a simulated flight controller between controller and plant: commands
            are then thrust and body-rate or attitude setpoints (None: the paper's input).
    """

    params: QuadrotorParams | Any
    reference: Reference
    disturbance: Disturbance = field(default_factory=Zero)
    grid: TimeGrid = field(default_factory=TimeGrid)
    initial: InitialCondition = "reference"
    noise: MeasurementNoise | None = None
    bounds: SafetyBounds = field(default_factory=SafetyBounds)
    faults: tuple[Fault, ...] = ()
    latency: Latency | None = None
    estimator: StateEstimator | None = None
    variation: TrialVariation | None = None
    autopilot: AutopilotSettings | None = None

    def __post_init__(self) -> None:
        if self.initial not in INITIAL_CONDITIONS:
            raise ValueError(f"initial: expected one of {', '.join(INITIAL_CONDITIONS)}, "
                             f"got {self.initial!r}")
        if isinstance(self.params, ExternalPlant):
            refused = [f.describe() for f in self.faults
                       if isinstance(f, RotorLoss | ActuatorSaturation)]
            if refused or self.latency is not None or self.autopilot is not None:
                raise ValueError("params: an external plant flies without rotor faults, "
                                 "latency or a simulated autopilot (its command interface is "
                                 "its own)")
        elif self.autopilot is not None:
            self.autopilot.bundle(self.params, self.grid.plant_dt)  # its rate fits the plant's
        if self.estimator is not None and self.noise is not None:
            raise ValueError("noise: with a state estimator the sensors' noise is the "
                             "estimator's; leave noise out")


def initial_state(params: QuadrotorParams, reference: Reference, mode: InitialCondition,
                  t0: float = 0.0, force: np.ndarray | None = None) -> np.ndarray:
    """The 12-state at ``t0``: on the reference (flat inversion), in its trim under the
    disturbance force ``force`` ((3, 3), N, world frame, at t0, t0 + h, t0 + 2h with
    h = :data:`TRIM_STEP`; mode "trim", where it is required), or at rest."""
    if mode == "trim" and (force is None or np.shape(force) != (3, 3)):
        raise ValueError("force: the trim start needs the disturbance force (3, 3) at "
                         "t0, t0 + h, t0 + 2h")
    ref = reference.evaluate(t0)
    x = np.zeros(12)
    x[:3] = ref.position[0]
    x[5] = ref.yaw[0]
    if mode == "rest":
        return x
    x[6:9] = ref.velocity[0]
    times = t0 + TRIM_STEP * np.arange(3.0)
    # a plant with aerodynamics starts in the trim of its own drag (plant/trim.py)
    aero = start_force(params, reference, times, force if mode == "trim" else None)
    if mode == "trim" or aero is not None:
        # one-sided differences: a disturbance need not be defined before the trial starts
        samples = reference.evaluate(times)
        _, phi, theta = thrust_and_attitude(samples.acceleration, samples.yaw, params.mass,
                                            params.gravity, force if aero is None else aero)
        x[3], x[4] = phi[0], theta[0]
        x[9] = (-3 * phi[0] + 4 * phi[1] - phi[2]) / (2 * TRIM_STEP)
        x[10] = (-3 * theta[0] + 4 * theta[1] - theta[2]) / (2 * TRIM_STEP)
        x[11] = ref.yaw_rate[0]
        return x
    h = 1e-5  # attitude rates by central difference of the exact inversion
    samples = reference.evaluate(np.array([t0 - h, t0, t0 + h]))
    _, phi, theta = thrust_and_attitude(samples.acceleration, samples.yaw, params.mass,
                                        params.gravity)
    x[3], x[4] = phi[1], theta[1]
    x[9] = (phi[2] - phi[0]) / (2 * h)
    x[10] = (theta[2] - theta[0]) / (2 * h)
    x[11] = ref.yaw_rate[0]
    return x


#: Step of the one-sided differences giving the initial attitude rates, s.
TRIM_STEP = 1e-5


def initial_rotor_forces(params: QuadrotorParams, reference: Reference, state: np.ndarray,
                         mode: InitialCondition, force: np.ndarray | None = None
                         ) -> np.ndarray:
    """Rotor forces (4,), N, that hold the initial state's thrust (level at rest; with the
    disturbance force ``force`` (3,) N in mode "trim"): equal, a quarter of it each."""
    acc = np.zeros(3) if mode == "rest" else reference.evaluate(0.0).acceleration[0]
    d = force if mode == "trim" else None
    if mode != "rest":
        aero = start_force(params, reference, np.zeros(1), None if d is None else d[None])
        d = d if aero is None else aero[0]
    thrust, _, _ = thrust_and_attitude(acc, state[5], params.mass, params.gravity, d)
    return np.full(4, 0.25 * float(thrust))


@dataclass(frozen=True)
class PreparedTrial:
    """One trial's compiled-loop inputs, built once (:func:`prepare`).

    Attributes:
        data: what the loop reads (plant, disturbance, sensor, faults, reference, bounds).
        state0: initial 12-state.
        plant0, actuator0: initial plant and actuator state.
        reference_yaw: desired yaw at the control instants, (N + 1,), rad.
        sensing_size: length of the measurement chain's state.
        command0: the input acting before the first command does (latency), (4,).
        pending: how many commands can be in flight at once (latency).
    """

    data: loop.LoopData
    state0: np.ndarray
    plant0: np.ndarray
    actuator0: np.ndarray
    reference_yaw: np.ndarray
    sensing_size: int = 0
    command0: np.ndarray = field(default_factory=lambda: np.zeros(4))
    pending: int = 2

    @property
    def steps(self) -> int:
        return int(self.data.sensor.mode.shape[0])

    def new_state(self) -> loop.LoopState:
        """The loop state at the start of the trial (fresh arrays)."""
        return loop.LoopState(self.plant0.copy(), self.actuator0.copy(), np.full(12, np.nan),
                              np.zeros(self.sensing_size),
                              new_commands(self.pending, self.command0), np.empty(12),
                              np.zeros(AUTOPILOT_STATE))

    def new_log(self, controller_state_size: int) -> loop.TrialLog:
        """Empty logs for the trial, with the initial instant written."""
        n = self.steps
        log = loop.TrialLog(
            states=np.empty((n + 1, 12)), plant_states=np.empty((n + 1, self.plant0.size)),
            actuator=np.empty((n + 1, 4)), measurements=np.empty((n, 12)),
            controller_states=np.empty((n, controller_state_size)),
            inputs=np.empty((n, 4)), applied=np.empty((n, 4)),
            flags=np.zeros(n, dtype=np.int64))
        log.states[0] = self.state0
        log.plant_states[0] = self.plant0
        log.actuator[0] = self.actuator0
        return log


@dataclass(frozen=True)
class _Shared:
    """What every trial of a scenario shares, computed once (:func:`_shared`).

    Attributes:
        reference_position: desired position at the control instants, (N + 1, 3), m;
            reference_yaw: desired yaw there, (N + 1,), rad.
        state12: the initial 12-state before any per-trial variation.
        forces: the rotor forces (4,), N, that hold it.
        faults: the fault schedule (per period, and the extra force on the half-step grid).
        effective: the plant step from which each period's command acts (N,) int64, or None
            when the latency is drawn per trial (jitter).
    """

    reference_position: np.ndarray
    reference_yaw: np.ndarray
    state12: np.ndarray
    forces: np.ndarray
    faults: FaultSchedule
    effective: np.ndarray | None


def _shared_of(params: object, reference: Reference, grid: TimeGrid, initial: InitialCondition,
               faults: tuple[Fault, ...], latency: Latency | None) -> _Shared:
    ref = reference.evaluate(grid.times)
    # the trim start depends on each trial's disturbance: prepare() computes it
    mode = "reference" if initial == "trim" else initial
    x12 = initial_state(params, reference, mode)  # type: ignore[arg-type]
    forces = initial_rotor_forces(params, reference, x12, mode)  # type: ignore[arg-type]
    schedule_ = schedule(faults, grid, float(getattr(params, "max_rotor_thrust", math.inf)))
    effective = None
    lat = latency if latency is not None else Latency()
    if lat.jitter == 0.0:  # then the trial index is not read
        effective = lat.effective_steps(grid.steps, grid.plant_substeps, grid.control_period, 0)
    return _Shared(np.ascontiguousarray(ref.position, dtype=float),
                   np.asarray(ref.yaw, dtype=float), x12, forces, schedule_, effective)


_shared_cached = functools.lru_cache(maxsize=8)(_shared_of)


def _shared(scenario: Scenario) -> _Shared:
    """The trial-independent part of ``prepare``: the reference samples, initial state and
    fault schedule are the same for every trial (every rollout of a batch) and cost about as
    much Python time as realizing a gust, so they are computed once per scenario. Only
    value-hashed parts (frozen dataclasses) are cached: an object hashed by identity could
    change under the cache."""
    key = (scenario.params, scenario.reference, scenario.grid, scenario.initial,
           scenario.faults, scenario.latency)
    if isinstance(scenario.params, ExternalPlant) or not all(map(_by_value, key)):
        return _shared_of(*key)
    try:
        return _shared_cached(*key)  # type: ignore[arg-type]  # hashable: _by_value
    except TypeError:  # a part is not hashable after all (e.g. holds an array)
        return _shared_of(*key)


def _by_value(obj: object) -> bool:
    return obj is None or type(obj).__hash__ is not object.__hash__


@functools.lru_cache(maxsize=8)
def _invariant_samples(disturbance: Disturbance, grid: TimeGrid, offset: float) -> np.ndarray:
    return np.ascontiguousarray(disturbance.realize(grid.half_step_times + offset, 0),
                                dtype=float)


def _realize_disturbance(disturbance: Disturbance, grid: TimeGrid, offset: float,
                         trial: int) -> np.ndarray:
    """The disturbance at the half plant steps of trial ``trial`` (clock shifted by
    ``offset`` s), (2 N S + 1, 6) float64, C-contiguous (a fresh array unless it is the one
    a user's ``realize`` returned).

    What does not vary from trial to trial (a deterministic model, or the leading
    deterministic parts of a :class:`~quadilc.disturbances.Sum`, e.g. the paper's disturbance
    under a gust) is realized once per grid and copied; the rest is added to the copy in the
    sum's order, so the samples are the ones ``disturbance.realize`` gives, bit for bit.
    """
    parts: tuple[Disturbance, ...] = ()
    whole = len(disturbance.parts) if isinstance(disturbance, Sum) else 0
    if not varies_by_trial(disturbance):
        invariant: Disturbance | None = disturbance
    elif isinstance(disturbance, Sum):
        m = 0
        while m < len(disturbance.parts) and not varies_by_trial(disturbance.parts[m]):
            m += 1
        invariant = Sum(disturbance.parts[:m]) if m else None
        parts = disturbance.parts[m:]
    else:
        invariant = None
    samples = None
    if invariant is not None and _by_value(invariant):
        try:
            samples = _invariant_samples(invariant, grid,  # type: ignore[arg-type]
                                         float(offset)).copy()
        except TypeError:  # not hashable after all
            samples = None
    if samples is None:
        return np.ascontiguousarray(disturbance.realize(grid.half_step_times + offset, trial),
                                    dtype=float)
    if parts:
        times = grid.half_step_times + offset
        for i, part in enumerate(parts, start=whole - len(parts)):
            add_realization(part, times, trial, samples, f"disturbance.parts[{i}]")
    return samples


def prepare(scenario: Scenario, trial: int = 0) -> PreparedTrial:
    """Realize trial ``trial`` of ``scenario`` (disturbance, noise, faults) for the loop."""
    params, grid = scenario.params, scenario.grid
    n, n_sub = grid.steps, grid.plant_substeps
    shared = _shared(scenario)
    deviation, offset, thrust_scale = np.zeros(12), 0.0, 1.0
    if scenario.variation is not None:
        deviation, offset, thrust_scale = scenario.variation.realize(trial)
    d_half = _realize_disturbance(scenario.disturbance, grid, offset, trial)
    if d_half.shape != (2 * n * n_sub + 1, 6):
        raise ValueError(f"disturbance: realize() returned shape {d_half.shape}, "
                         f"expected {(2 * n * n_sub + 1, 6)}")
    chain: object
    if scenario.estimator is not None:
        chain = scenario.estimator.realize(n, grid.control_period, trial)
    else:
        chain = DirectSensor(np.ascontiguousarray(scenario.noise.sample(n, trial), dtype=float)
                             if scenario.noise is not None else np.zeros((n, 12)))
    latency = scenario.latency if scenario.latency is not None else Latency()
    effective = (shared.effective.copy() if shared.effective is not None
                 else latency.effective_steps(n, n_sub, grid.control_period, trial))
    pending = int(math.ceil((latency.delay + latency.jitter) / grid.control_period)) + 2
    faults = shared.faults
    if scenario.faults:
        d_half = d_half.copy()  # a user's realize() may hand out an array it keeps
        d_half[:, :3] += faults.extra_force
    x12 = shared.state12.copy()
    forces = shared.forces.copy()
    if scenario.initial == "trim":  # in the disturbance force this trial starts in
        times = offset + TRIM_STEP * np.arange(3.0)
        force0 = np.asarray(scenario.disturbance.realize(times, trial), dtype=float)[:, :3]
        x12 = initial_state(params, scenario.reference, "trim", force=force0)
        forces = initial_rotor_forces(params, scenario.reference, x12, "trim", force0[0])
    efficiency = faults.efficiency.copy()
    if scenario.variation is not None:
        x12 = x12 + deviation
        efficiency = efficiency * thrust_scale
    if isinstance(params, ExternalPlant):  # flown from Python: its state is its own
        plant, plant0, actuator0 = None, x12.copy(), forces.copy()
    else:
        plant = plant_kernel(params)
        size, act_size = STATE_SIZES[type(plant)]
        plant0, actuator0 = np.empty(size), np.empty(act_size)
        reset(plant, plant0, actuator0, x12, forces)
    data = loop.LoopData(
        plant=plant, disturbance=d_half, plant_dt=grid.plant_dt, substeps=n_sub,
        sensor=loop.Sensor(chain, faults.measurement.copy()),
        actuation=loop.Actuation(efficiency, faults.max_rotor_thrust.copy(), effective),
        reference=shared.reference_position.copy(),
        bounds=scenario.bounds.kernel(),
        autopilot=(DirectInput() if scenario.autopilot is None
                   else scenario.autopilot.bundle(params, grid.plant_dt)))
    command0 = np.array([forces.sum(), 0.0, 0.0, 0.0])
    if scenario.autopilot is not None:  # the setpoint that holds the initial state
        command0[1:] = x12[3:6] if scenario.autopilot.mode == "attitude" else 0.0
    return PreparedTrial(data, x12, plant0, actuator0, shared.reference_yaw.copy(),
                         ESTIMATOR_STATE if scenario.estimator is not None else 0,
                         command0, pending)


def check_controller(scenario: Scenario, controller: Controller) -> None:
    """A clear error when ``controller`` was built for another reference, period or length."""
    grid = scenario.grid
    period = getattr(controller, "control_period", None)
    if period is None or abs(float(period) - grid.control_period) > 1e-12 * grid.control_period:
        raise ValueError(f"controller: {getattr(controller, 'name', controller)!r} runs at "
                         f"{period} s, the scenario's control period is {grid.control_period} s")
    ref = getattr(controller, "reference", None)
    if ref is not None and ref != scenario.reference:
        raise ValueError(f"controller: {controller.name!r} was built for {ref!r}, the "
                         f"scenario flies {scenario.reference!r}")
    steps = getattr(controller, "steps", None)
    if steps is not None and steps != grid.steps:
        raise ValueError(f"controller: {controller.name!r} was built for "
                         f"{steps * grid.control_period:g} s trials, the scenario's last "
                         f"{grid.duration:g} s")


def run_trial(scenario: Scenario, controller: Controller, trial: int = 0) -> TrialResult:
    """Fly one trial: reference → controller → plant ← disturbance, period by period.

    Calls ``controller.begin_trial()``, ``compute`` once per control period (or the compiled
    equivalent) and ``end_trial()``. Stops early, with the status saying why, when the state
    stops being finite, a safety bound is crossed, or the controller returns a non-finite
    command.
    """
    check_controller(scenario, controller)
    prep = prepare(scenario, trial)
    controller.begin_trial()
    if isinstance(scenario.params, ExternalPlant):
        log = prep.new_log(0)
        code, k = _fly_external(prep, scenario.params, controller, log)
    elif isinstance(controller, CompiledController):
        spec = controller.kernel_spec()
        log = prep.new_log(spec.state.shape[0])
        code, k = _fly_compiled(prep, controller, spec, log)
        flown = k + 1 if code != loop.GO else k
        controller.absorb(CompiledFlight(log.measurements[:flown],
                                         log.controller_states[:flown], log.flags[:flown],
                                         log.inputs[:flown]))
    else:
        log = prep.new_log(0)
        code, k = _fly_python(prep, controller, log)
    controller.end_trial()
    return trial_result(scenario, prep, log, code, k, trial, controller)


def _fly_compiled(prep: PreparedTrial, controller: CompiledController, spec: Any,
                  log: loop.TrialLog) -> tuple[int, int]:
    """The whole trial in compiled code; paused at the controller's ``checkpoints()``
    (if it has any) for its ``checkpoint(k, flight, feedforward)`` to rewrite the
    feedforward read from period k on (a clock offset estimated from the trial so far,
    :mod:`quadilc.learning.clock`)."""
    ffs = np.ascontiguousarray(spec.feedforward, dtype=float)
    st = prep.new_state()
    stops: tuple[int, ...] = getattr(controller, "checkpoints", tuple)()
    data, k0 = prep.data, 0
    for stop in stops:  # the loop flies to the end of its sensor's schedule: cut it there
        part = data._replace(sensor=data.sensor._replace(mode=data.sensor.mode[:stop]))
        code, k = loop.fly(k0, part, spec.bundle, spec.state, ffs, st, log)
        if code != loop.GO:
            return code, k
        controller.checkpoint(stop, CompiledFlight(  # type: ignore[attr-defined]
            log.measurements[:stop], log.controller_states[:stop], log.flags[:stop],
            log.inputs[:stop]), ffs)
        k0 = stop
    return loop.fly(k0, data, spec.bundle, spec.state, ffs, st, log)  # type: ignore[no-any-return]


def _fly_python(prep: PreparedTrial, controller: Controller, log: loop.TrialLog
                ) -> tuple[int, int]:
    data, st = prep.data, prep.new_state()
    times = np.arange(prep.steps + 1) * (data.plant_dt * data.substeps)
    meas = np.empty(12)
    held = np.empty(4)  # the command, copied into an array of one fixed type
    # entry points: the same argument types every period, so numba's typing is done once
    sense = entry_point(loop.sense_period, 0, data, st, meas)
    actuate = entry_point(loop.actuate_period, 0, data, st, held, log)
    for k in range(prep.steps):
        sense(k, data, st, meas)
        log.measurements[k] = meas
        u = np.asarray(controller.compute(float(times[k]), meas.copy()), dtype=float)
        if u.shape != (4,) or not np.all(np.isfinite(u)):
            log.inputs[k] = u if u.shape == (4,) else np.nan
            return loop.BAD_COMMAND, k
        held[:] = u
        code = actuate(k, data, st, held, log)
        if code != loop.GO:
            return code, k
    return loop.GO, prep.steps


def _fly_external(prep: PreparedTrial, plant: ExternalPlant, controller: Controller,
                  log: loop.TrialLog) -> tuple[int, int]:
    data, st = prep.data, prep.new_state()
    s = data.substeps
    period = data.plant_dt * s
    plant.reset(prep.state0, prep.actuator0)
    meas = np.empty(12)
    log.actuator[:] = np.nan  # the plant's own actuator state is not observed
    for k in range(prep.steps):
        true12 = np.ascontiguousarray(plant.plant.state12(), dtype=float)
        loop.sense_from(k, data.sensor, st, true12, meas)
        log.measurements[k] = meas
        u = np.asarray(controller.compute(k * period, meas.copy()), dtype=float)
        if u.shape != (4,) or not np.all(np.isfinite(u)):
            log.inputs[k] = u if u.shape == (4,) else np.nan
            return loop.BAD_COMMAND, k
        log.inputs[k] = u
        log.applied[k] = plant.advance(u, data.disturbance[2 * k * s: 2 * (k + 1) * s + 1],
                                       data.plant_dt, s)
        x = np.ascontiguousarray(plant.plant.state12(), dtype=float)
        log.states[k + 1] = x
        log.plant_states[k + 1] = x
        code = loop.violation(x, data.reference[k + 1], data.bounds)
        if code != loop.GO:
            return code, k
    return loop.GO, prep.steps


def _reason(code: int, x: np.ndarray, ref: np.ndarray, bounds: loop.Bounds) -> str:
    err = float(np.linalg.norm(x[:3] - ref))
    if code == loop.NONFINITE:
        return "non-finite state"
    if code == loop.SAFETY_STOP:
        return f"safety stop: deviation {err:.3f} m > {bounds.stop_distance} m"
    if code == loop.POSITION:
        return f"position error {err:.2f} m > {bounds.max_position_error} m"
    if code == loop.TILT:
        return f"tilt beyond {bounds.max_tilt:.2f} rad"
    return f"below the floor z={bounds.floor} m"


_KINDS = {loop.SAFETY_STOP: ExitKind.STOPPED, loop.FLOOR: ExitKind.CRASHED}


def trial_result(scenario: Scenario, prep: PreparedTrial, log: loop.TrialLog, code: int,
                 k: int, trial: int, controller: Controller) -> TrialResult:
    """The :class:`TrialResult` of a flown trial from its logs and stop ``(code, k)``."""
    grid = scenario.grid
    n, n_sub = grid.steps, grid.plant_substeps
    times = grid.times
    status = ExitStatus(ExitKind.COMPLETED)
    kept = n + 1  # state samples kept in the log: never a non-finite one
    if code == loop.BAD_COMMAND:
        status = ExitStatus(ExitKind.CRASHED, float(times[k]),
                            f"controller returned {log.inputs[k].copy()!r}")
        kept = k + 1
    elif code != loop.GO:
        x = log.states[k + 1]
        reason = _reason(code, x, prep.data.reference[k + 1], prep.data.bounds)
        status = ExitStatus(_KINDS.get(code, ExitKind.DIVERGED), float(times[k + 1]), reason)
        kept = k + 2 if code != loop.NONFINITE else k + 1
    m = kept
    return TrialResult(
        times=times[:m].copy(), states=log.states[:m].copy(),
        reference=prep.data.reference[:m].copy(), reference_yaw=prep.reference_yaw[:m].copy(),
        inputs=log.inputs[:m - 1].copy(), applied_inputs=log.applied[:m - 1].copy(),
        disturbances=prep.data.disturbance[0:2 * n * n_sub:2 * n_sub][:m - 1].copy(),
        status=status, trial=trial, diagnostics=controller.diagnostics,
        events=tuple(f.describe() for f in scenario.faults),
        measurements=log.measurements[:m - 1].copy(),
        rotor_states=log.actuator[:m].copy(), plant_states=log.plant_states[:m].copy())


def bound_violation(x: np.ndarray, ref_pos: np.ndarray, bounds: SafetyBounds) -> str:
    """Why the 12-state ``x`` ends the trial against ``ref_pos`` (3,), or "" if it does not."""
    b = bounds.kernel()
    state = np.ascontiguousarray(x, dtype=float)
    ref = np.ascontiguousarray(ref_pos, dtype=float)
    code = loop.violation(state, ref, b)
    return "" if code == loop.GO else _reason(code, state, ref, b)
