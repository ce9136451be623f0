"""Scenario files (TOML): parsed and validated once at the boundary into typed objects.

Every error is one line naming the key: ``ConfigError("grid.duration: must be > 0, got -1")``.
A document that parses is one that ``quadilc run`` can fly: every controller is built against
the scenario here, and the run's size is held to :class:`Limits` (``[limits]``).

Seeds: every random component that names no ``seed`` of its own (a ``dryden`` disturbance
part, the ``[noise]`` table) gets one derived from ``[experiment] seed`` (default 0):
``SeedSequence([seed, i]).generate_state(1)[0]``, with i = 0 for the noise and i = 1, 2, ...
for the random disturbance parts in document order, i = 101, 102, 103 for ``[latency]``,
``[estimator]`` and ``[variation]``. So changing ``[experiment] seed`` redraws every such
component, and each gets its own stream. The derived seeds are written into
:attr:`ExperimentConfig.raw` (and so into ``summary.json``).
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadilc.control.controllers import FeedbackController
from quadilc.disturbances import (
    Disturbance,
    MeasurementNoise,
    make_disturbance,
    make_measurement_noise,
)
from quadilc.disturbances.registry import DISTURBANCES
from quadilc.experiments.registry import CONTROLLERS, LEARNING, make_controller
from quadilc.learning.clock import ClockSettings
from quadilc.learning.controller import LearningController
from quadilc.learning.start import StartSettings
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference, make_reference
from quadilc.sim.autopilot import AutopilotSettings
from quadilc.sim.external import ExternalPlant
from quadilc.sim.faults import make_fault
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import INITIAL_CONDITIONS, SafetyBounds, Scenario
from quadilc.sim.sensing import Latency, StateEstimator, TrialVariation


class ConfigError(ValueError):
    """A configuration problem; the message names the key."""


SCHEMA: dict[str, set[str]] = {
    "": {"name", "description", "vehicle", "model", "reference", "disturbance", "noise",
         "grid", "experiment", "bounds", "faults", "limits", "autopilot", "latency",
         "estimator", "variation", "clock", "start"},
    "vehicle": {"preset", "thrust_to_weight", "motor_time_constant", "mass", "arm_length", "Ix",
                "Iy", "Iz", "gravity", "yaw_moment_coefficient", "plant", "layout",
                "aerodynamics", "rotor_speed_max", "drag_scale"},
    "model": {"mass_scale", "inertia_scale", "drag"},
    "grid": {"duration", "control_period", "plant_substeps", "initial"},
    "experiment": {"trials", "controllers", "seed"},
    "bounds": {"max_position_error", "max_tilt", "floor", "stop_distance"},
    "limits": {"max_steps", "max_trials", "max_memory_gb"},
}

#: Deepest nesting of tables and arrays accepted in a document (the shipped ones use 4).
MAX_DEPTH = 32
#: A control period below this is taken to be the mistake when a trial has too many steps.
FAST_CONTROL_PERIOD = 1e-4  # s

# Bytes held per control period, measured with ``ru_maxrss`` on the paper scenario (20-400 s):
# the flight's own arrays, the disturbance at every RK4 stage (per plant sub-step), a stored
# trial log (per trial and controller), and a learning controller's lifted model and records.
_BYTES_PER_STEP = 1500
_BYTES_PER_SUBSTEP = 2 * 6 * 8
_BYTES_PER_LOGGED_STEP = 256
_BYTES_PER_LEARNING_STEP = 24_000


@dataclass(frozen=True)
class Limits:
    """How big a run may be (``[limits]``); larger ones are refused before flying.

    Attributes:
        max_steps: control periods per trial (duration / control_period).
        max_trials: trials per controller.
        max_memory_gb: estimated peak memory of the run, GB (1e9 bytes): per control period
            about 1.5 kB, plus 96 B per plant sub-step, plus 256 B per trial and controller
            for the stored logs, plus 24 kB when a learning controller flies.
    """

    max_steps: int = 1_000_000
    max_trials: int = 1000
    max_memory_gb: float = 4.0


@dataclass(frozen=True)
class ExperimentConfig:
    """A resolved scenario plus which controllers fly it and for how many trials."""

    name: str
    scenario: Scenario
    model: QuadrotorParams  # the controllers' model of the vehicle
    controllers: tuple[str, ...]
    trials: int
    seed: int
    raw: dict[str, Any] = field(default_factory=dict)  # the document, derived seeds filled in
    limits: Limits = field(default_factory=Limits)
    output: str = "moments"  # what the controllers command (the autopilot's setpoints)
    drag: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the model's linear drag, 1/s
    #: learning controllers align trials on the disturbance's clock (learning/clock.py)
    clock: ClockSettings | None = None
    #: learning controllers correct each trial for its start (learning/start.py)
    start: StartSettings | None = None

    def controller(self, name: str) -> FeedbackController | LearningController:
        """A fresh controller ``name`` for this experiment's flight."""
        grid = self.scenario.grid
        ctl = make_controller(name, self.scenario.reference, self.model, grid.control_period,
                              grid.duration, self.output, self.drag)
        if isinstance(ctl, LearningController):
            if self.clock is not None:
                ctl.clock = self.clock
            if self.start is not None:
                ctl.start = self.start
        return ctl


def _check_keys(table: dict[str, Any], section: str) -> None:
    allowed = SCHEMA[section]
    for key in table:
        if key not in allowed:
            where = f"{section}.{key}" if section else key
            raise ConfigError(f"{where}: unknown key; expected one of {', '.join(sorted(allowed))}")


def _number(table: dict[str, Any], section: str, key: str, default: float) -> float:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{section}.{key}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{section}.{key}: must be finite, got {value}")
    return float(value)


def _int(table: dict[str, Any], section: str, key: str, default: int) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{section}.{key}: expected an integer, got {value!r}")
    return value


def _table(raw: dict[str, Any], key: str) -> dict[str, Any]:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: expected a table, got {value!r}")
    return value


def _check_tree(value: Any, where: str) -> None:
    """Every leaf finite, no dates or times, nesting at most :data:`MAX_DEPTH` (iterative:
    a 2000-deep array must give one line, not a RecursionError)."""
    stack: list[tuple[Any, str, int]] = [(value, where, 0)]
    while stack:
        node, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            top = path.split(".")[1] if path.count(".") else path
            raise ConfigError(f"{top.split('[')[0]}: nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, float) and not math.isfinite(node):
            raise ConfigError(f"{path}: must be finite, got {node}")
        if isinstance(node, datetime.date | datetime.time):
            raise ConfigError(f"{path}: dates and times are not accepted, got {node}")
        if isinstance(node, dict):
            stack.extend((v, f"{path}.{k}", depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{path}[{i}]", depth + 1) for i, v in enumerate(node))


def _positive_int(table: dict[str, Any], section: str, key: str, default: int) -> int:
    value = _int(table, section, key, default)
    if value < 1:
        raise ConfigError(f"{section}.{key}: must be >= 1, got {value}")
    return value


def limits_from(table: dict[str, Any]) -> Limits:
    _check_keys(table, "limits")
    base = Limits()
    mem = _number(table, "limits", "max_memory_gb", base.max_memory_gb)
    if mem <= 0:
        raise ConfigError(f"limits.max_memory_gb: must be > 0, got {mem}")
    return Limits(_positive_int(table, "limits", "max_steps", base.max_steps),
                  _positive_int(table, "limits", "max_trials", base.max_trials), mem)


def _derive_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _with_derived_seeds(raw: dict[str, Any], seed: int) -> dict[str, Any]:
    """A copy of ``raw`` where every random component without a seed has a derived one."""
    out = copy.deepcopy(raw)
    if isinstance(out.get("noise"), dict) and "seed" not in out["noise"]:
        out["noise"]["seed"] = _derive_seed(seed, 0)
    count = 0
    stack = [out.get("disturbance")]
    order = []
    while stack:  # depth-first, in document order
        spec = stack.pop()
        if not isinstance(spec, dict):
            continue
        order.append(spec)
        parts = spec.get("parts")
        children = ([*parts] if isinstance(parts, list) else []) + [spec.get("part")]
        stack.extend(reversed(children))
    for spec in order:
        kind = spec.get("type")
        cls = DISTURBANCES.get(kind) if isinstance(kind, str) else None
        if cls is not None and dataclasses.is_dataclass(cls) and "seed" not in spec and \
                "seed" in {f.name for f in dataclasses.fields(cls)}:
            count += 1
            spec["seed"] = _derive_seed(seed, count)
    return out


def vehicle_from(table: dict[str, Any]) -> QuadrotorParams:
    _check_keys(table, "vehicle")
    preset = table.get("preset", "paper")
    if preset not in ("paper", "paper-literal"):
        raise ConfigError(f"vehicle.preset: expected 'paper' or 'paper-literal', got {preset!r}")
    base = QuadrotorParams()
    fields = {k: _number(table, "vehicle", k, getattr(base, k))
              for k in ("mass", "arm_length", "Ix", "Iy", "Iz", "gravity",
                        "yaw_moment_coefficient", "motor_time_constant")}
    try:
        params = QuadrotorParams(**fields)
        if preset == "paper":
            params = params.with_thrust_to_weight(
                _number(table, "vehicle", "thrust_to_weight", 2.5))
        elif "thrust_to_weight" in table:
            raise ConfigError("vehicle.thrust_to_weight: the paper-literal preset has no "
                              "rotor limits")
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"vehicle.{exc}") from None
    return params


PLANTS = ("paper", "rigid-body", "rotorpy")


def plant_from(table: dict[str, Any], params: QuadrotorParams, command: str,
               rate_gain: float = AutopilotSettings.rate_gain) -> Any:
    """The flown plant of ``[vehicle]``: the paper model itself, the compiled rigid body built
    from it, or RotorPy's (an external plant flown through ``command``; its own rate loop,
    ``cmd_ctbr``, with the gain ``rate_gain``, 1/s)."""
    plant = table.get("plant", "paper")
    if plant not in PLANTS:
        raise ConfigError(f"vehicle.plant: expected one of {', '.join(PLANTS)}, got {plant!r}")
    if plant == "paper":
        for key in ("layout", "aerodynamics", "rotor_speed_max", "drag_scale"):
            if key in table:
                raise ConfigError(f"vehicle.{key}: only for plant = 'rigid-body' or 'rotorpy'")
        return params
    from quadilc.plant.rigid_body import RigidBodyParams

    layout = table.get("layout", "plus")
    if layout not in ("plus", "x"):
        raise ConfigError(f"vehicle.layout: expected 'plus' or 'x', got {layout!r}")
    aero = table.get("aerodynamics", True)
    if not isinstance(aero, bool):
        raise ConfigError(f"vehicle.aerodynamics: expected true or false, got {aero!r}")
    try:
        rb = RigidBodyParams.from_quadrotor(
            params, layout=layout, aerodynamics=aero,
            rotor_speed_max=_number(table, "vehicle", "rotor_speed_max", 1000.0),
            drag_scale=_number(table, "vehicle", "drag_scale", 1.0))
    except ValueError as exc:
        raise ConfigError(f"vehicle.{exc}") from None
    if plant == "rigid-body":
        return rb
    from quadilc.plant.rotorpy_backend import (
        PAPER_KD_ATT,
        PAPER_KP_ATT,
        RotorPyPlant,
        rotorpy_available,
    )

    if not rotorpy_available():
        raise ConfigError("vehicle.plant: 'rotorpy' needs RotorPy (pip install "
                          "'quadilc[rotorpy]')")
    # its attitude loop (cmd_ctatt) with the gains RotorPyPlant.paper flies: RotorPy's scalar
    # defaults ask for yaw moments far beyond the vehicle's yaw authority
    vehicle = rb.to_rotorpy(k_w=rate_gain, kp_att=PAPER_KP_ATT, kd_att=PAPER_KD_ATT)
    return ExternalPlant(RotorPyPlant(vehicle, aero=aero,
                                      input_arm_length=rb.input_arm_length, gravity=rb.gravity),
                         command, params.mass, params.gravity)


def model_drag(model_t: dict[str, Any], vehicle_t: dict[str, Any],
               params: QuadrotorParams) -> tuple[float, float, float]:
    """``[model] drag``: the controllers' body-frame linear drag per unit mass, 1/s.

    Three numbers ``[d_x, d_y, d_z]``, or ``"vehicle"``: the linear rotor drag of the flown
    rigid-body (or RotorPy) vehicle at hover (:func:`~quadilc.control.controllers.
    drag_from_vehicle`), what a vehicle description gives its owner. Absent: no drag model.
    """
    value = model_t.get("drag", [0.0, 0.0, 0.0])
    if value == "vehicle":
        if vehicle_t.get("plant", "paper") == "paper":
            raise ConfigError("model.drag: 'vehicle' needs plant = 'rigid-body' or 'rotorpy' "
                              "(the paper plant has no drag)")
        from quadilc.control.controllers import drag_from_vehicle

        rb = plant_from({**vehicle_t, "plant": "rigid-body"}, params, "moments")
        return drag_from_vehicle(rb)
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) and v >= 0.0 for v in value)):
        raise ConfigError("model.drag: expected 'vehicle' or three finite numbers >= 0 "
                          f"(1/s), got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _settings(raw: dict[str, Any], key: str, cls: type, seed: int | None = None) -> Any:
    """A settings dataclass from an optional table, errors naming the key (None if absent)."""
    if key not in raw:
        return None
    table = dict(_table(raw, key))
    names = {f.name for f in dataclasses.fields(cls)}
    for k in table:
        if k not in names:
            raise ConfigError(f"{key}.{k}: unknown key; expected one of {', '.join(sorted(names))}")
    if seed is not None and "seed" in names and "seed" not in table:
        table["seed"] = raw[key]["seed"] = seed  # recorded with the results
    try:
        return cls(**table)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(key) else f"{key}.{msg}") from None


def parse_config(raw: dict[str, Any], name: str = "scenario") -> ExperimentConfig:
    """Validate a parsed TOML document into an :class:`ExperimentConfig`.

    Everything ``quadilc run`` would refuse is refused here (``quadilc check`` is this).
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"config: expected a table, got {type(raw).__name__}")
    _check_keys(raw, "")
    _check_tree(raw, "config")
    for key in ("name", "description"):
        if key in raw and not isinstance(raw[key], str):
            raise ConfigError(f"{key}: expected a string, got {type(raw[key]).__name__}")
    limits = limits_from(_table(raw, "limits"))
    exp_t = _table(raw, "experiment")
    _check_keys(exp_t, "experiment")
    seed = _int(exp_t, "experiment", "seed", 0)
    if seed < 0:
        raise ConfigError(f"experiment.seed: must be >= 0, got {seed}")
    raw = _with_derived_seeds(raw, seed)
    params = vehicle_from(_table(raw, "vehicle"))
    model_t = _table(raw, "model")
    _check_keys(model_t, "model")
    try:
        model = params.scaled(mass=_number(model_t, "model", "mass_scale", 1.0),
                              inertia=_number(model_t, "model", "inertia_scale", 1.0))
    except ValueError as exc:
        raise ConfigError(f"model.{exc}") from None

    ref_t = dict(_table(raw, "reference"))
    ref_name = ref_t.pop("type", "lemniscate")
    try:
        reference: Reference = make_reference(ref_name, **ref_t)
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith("reference") else f"reference.{msg}") from None

    dist_t = _table(raw, "disturbance")
    try:
        disturbance: Disturbance = make_disturbance(dist_t or {"type": "zero"})
    except (ValueError, TypeError) as exc:
        raise ConfigError(str(exc)) from None
    noise: MeasurementNoise | None = None
    if "noise" in raw:
        try:
            noise = make_measurement_noise(_table(raw, "noise"), path="noise")
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith("noise") else f"noise.{msg}") from None

    trials = _int(exp_t, "experiment", "trials", 5)
    if trials < 1:
        raise ConfigError(f"experiment.trials: must be >= 1, got {trials}")
    if trials > limits.max_trials:
        raise ConfigError(f"experiment.trials: {trials} is above limits.max_trials = "
                          f"{limits.max_trials} (raise it in [limits] to fly this many)")
    controllers = exp_t.get("controllers", ["pid", "mpc", "mpc-ilc", "mpc-ilc-paper",
                                            "smc-ilc", "robust-ilc"])
    if not isinstance(controllers, list) or not controllers:
        raise ConfigError("experiment.controllers: expected a non-empty list of names")
    for i, c in enumerate(controllers):
        if c not in CONTROLLERS:
            raise ConfigError(f"experiment.controllers: unknown controller {c!r}; choose from "
                              f"{', '.join(CONTROLLERS)}")
        if c in controllers[:i]:
            raise ConfigError(f"experiment.controllers: {c!r} is listed twice")

    grid = _grid(_table(raw, "grid"), limits, trials, controllers)
    grid_t = _table(raw, "grid")
    initial = grid_t.get("initial", "reference")
    if initial not in INITIAL_CONDITIONS:
        raise ConfigError(f"grid.initial: expected one of {', '.join(INITIAL_CONDITIONS)}, "
                          f"got {initial!r}")

    bounds = _bounds(_table(raw, "bounds"))
    fault_specs = raw.get("faults", [])
    if not isinstance(fault_specs, list):
        raise ConfigError("faults: expected an array of tables ([[faults]])")
    try:
        faults = tuple(make_fault(f, f"faults[{i}]") if isinstance(f, dict) else
                       make_fault({}, f"faults[{i}]") for i, f in enumerate(fault_specs))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    for i, fault in enumerate(faults):
        if fault.start >= grid.duration:
            raise ConfigError(f"faults[{i}].start: {fault.start} s is not inside the trial "
                              f"(grid.duration {grid.duration} s): it would never act")
    autopilot = _settings(raw, "autopilot", AutopilotSettings)
    output = autopilot.mode if autopilot is not None else "moments"
    plant = plant_from(_table(raw, "vehicle"), params, output,
                       autopilot.rate_gain if autopilot is not None else
                       AutopilotSettings.rate_gain)
    drag = model_drag(model_t, _table(raw, "vehicle"), params)
    if isinstance(plant, ExternalPlant) and autopilot is not None:
        extra = set(_table(raw, "autopilot")) - {"mode", "rate_gain"}
        if extra:
            raise ConfigError(f"autopilot.{sorted(extra)[0]}: RotorPy's plant runs its own "
                              "inner loop; only autopilot.mode and its rate_gain apply")
        autopilot = None  # the plant's own
    elif autopilot is not None:
        try:
            autopilot.bundle(plant, grid.plant_dt)
        except ValueError as exc:
            raise ConfigError(f"autopilot.{exc}") from None
        except ArithmeticError:  # a rate so small that its period overflows (or is 1/0)
            raise ConfigError(f"autopilot.rate_hz: {autopilot.rate_hz} Hz does not divide the "
                              f"plant rate {1.0 / grid.plant_dt:g} Hz") from None
    latency = _settings(raw, "latency", Latency, _derive_seed(seed, 101))
    estimator = _settings(raw, "estimator", StateEstimator, _derive_seed(seed, 102))
    variation = _settings(raw, "variation", TrialVariation, _derive_seed(seed, 103))
    clock = _settings(raw, "clock", ClockSettings)
    start = _settings(raw, "start", StartSettings)
    try:
        scenario = Scenario(
            params=plant, reference=reference, disturbance=disturbance, grid=grid,
            initial=initial, noise=noise, bounds=bounds, faults=faults, latency=latency,
            estimator=estimator, variation=variation, autopilot=autopilot)
    except ValueError as exc:  # a combination the scenario refuses: named by its first key
        msg = str(exc)
        key = msg.split(":")[0]
        named = key in SCHEMA or key in SCHEMA[""]  # a section of the document ("noise: ...")
        raise ConfigError(msg if named else f"vehicle.{msg}") from None
    for c in controllers:  # what run does first: a controller that cannot fly this is refused
        try:
            make_controller(c, reference, model, grid.control_period, grid.duration, output,
                            drag)
        except ValueError as exc:
            field_name = {"output": "autopilot.mode", "drag": "model.drag"}.get(
                str(exc).split(":")[0], "grid.control_period")
            raise ConfigError(f"{field_name}: controller {c!r} cannot fly this ({exc})") from None
    return ExperimentConfig(name=str(raw.get("name", name)), scenario=scenario, model=model,
                            controllers=tuple(controllers), trials=trials, seed=seed, raw=raw,
                            limits=limits, output=output, drag=drag, clock=clock,
                            start=start)


def _grid(grid_t: dict[str, Any], limits: Limits, trials: int,
          controllers: list[str]) -> TimeGrid:
    """The time grid, held to ``limits`` before anything the size of a trial is made."""
    _check_keys(grid_t, "grid")
    duration = _number(grid_t, "grid", "duration", 20.0)
    period = _number(grid_t, "grid", "control_period", 0.01)
    substeps = _int(grid_t, "grid", "plant_substeps", 10)
    if duration <= 0:
        raise ConfigError(f"grid.duration: must be > 0, got {duration}")
    if period <= 0:
        raise ConfigError(f"grid.control_period: must be > 0, got {period}")
    if substeps < 1:
        raise ConfigError(f"grid.plant_substeps: must be >= 1, got {substeps}")
    steps = duration / period  # may overflow to inf: still refused below, by name
    if not steps <= limits.max_steps:
        key = "grid.control_period" if period < FAST_CONTROL_PERIOD else "grid.duration"
        raise ConfigError(f"{key}: {duration:g} s at a control period of {period:g} s is "
                          f"{steps:.3g} control periods, above limits.max_steps = "
                          f"{limits.max_steps} (raise it in [limits] to fly this long)")
    # the estimate of the peak memory, by the field that drives each part
    n = math.ceil(steps)
    parts = {"grid.plant_substeps": n * substeps * _BYTES_PER_SUBSTEP,
             "experiment.trials": n * trials * len(controllers) * _BYTES_PER_LOGGED_STEP,
             "experiment.controllers": n * _BYTES_PER_LEARNING_STEP
             if any(c in LEARNING for c in controllers) else 0,
             "grid.duration": n * _BYTES_PER_STEP}
    total = sum(parts.values())
    if total > limits.max_memory_gb * 1e9:
        key = max(parts, key=lambda k: parts[k])
        raise ConfigError(f"{key}: this run needs about {total / 1e9:.3g} GB "
                          f"({n} control periods, {substeps} plant sub-steps each, {trials} "
                          f"trials x {len(controllers)} controllers), above "
                          f"limits.max_memory_gb = {limits.max_memory_gb:g} (raise it in "
                          "[limits] if the machine has the memory)")
    try:
        return TimeGrid(duration, period, substeps)
    except ValueError as exc:
        raise ConfigError(f"grid.{exc}") from None


def _bounds(b_t: dict[str, Any]) -> SafetyBounds:
    _check_keys(b_t, "bounds")
    floor = b_t.get("floor")
    if floor is not None:
        floor = _number(b_t, "bounds", "floor", 0.0)
    stop = b_t.get("stop_distance")
    if stop is not None:
        stop = _number(b_t, "bounds", "stop_distance", 0.0)
        if stop <= 0:
            raise ConfigError(f"bounds.stop_distance: must be > 0, got {stop}")
    max_err = _number(b_t, "bounds", "max_position_error", 10.0)
    if max_err <= 0:
        raise ConfigError(f"bounds.max_position_error: must be > 0, got {max_err}")
    tilt = _number(b_t, "bounds", "max_tilt", 0.5 * math.pi)
    if not 0 < tilt <= math.pi:
        raise ConfigError(f"bounds.max_tilt: must be in (0, pi] rad, got {tilt}")
    return SafetyBounds(max_err, tilt, floor, stop)


def read_toml(path: str | Path, what: str = "") -> dict[str, Any]:
    """A TOML document; a missing, binary or broken file is a one-line ConfigError."""
    p = Path(path)
    where = f"{what}: {p}" if what else str(p)
    if p.is_dir():
        raise ConfigError(f"{where}: is a directory, expected a TOML file")
    if not p.is_file():
        raise ConfigError(f"{where}: no such file")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not a text file") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested too deeply (at most {MAX_DEPTH} levels)") from None
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read it: {exc.strerror or exc}") from None


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate a TOML scenario file."""
    return parse_config(read_toml(path), Path(path).stem)


