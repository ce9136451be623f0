"""Scenario files (TOML): parsed and validated once at the boundary into typed objects.

Every error is one line naming the key: ``ConfigError("grid.duration: must be > 0, got -1")``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadilc.disturbances import (
    Disturbance,
    MeasurementNoise,
    make_disturbance,
    make_measurement_noise,
)
from quadilc.experiments.registry import CONTROLLERS
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference, make_reference
from quadilc.sim.faults import make_fault
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import SafetyBounds, Scenario


class ConfigError(ValueError):
    """A configuration problem; the message names the key."""


SCHEMA: dict[str, set[str]] = {
    "": {"name", "description", "vehicle", "model", "reference", "disturbance", "noise",
         "grid", "experiment", "bounds", "faults"},
    "vehicle": {"preset", "thrust_to_weight", "motor_time_constant", "mass", "arm_length", "Ix",
                "Iy", "Iz", "gravity", "yaw_moment_coefficient"},
    "model": {"mass_scale", "inertia_scale"},
    "grid": {"duration", "control_period", "plant_substeps", "initial"},
    "experiment": {"trials", "controllers", "seed"},
    "bounds": {"max_position_error", "max_tilt", "floor", "stop_distance"},
}


@dataclass(frozen=True)
class ExperimentConfig:
    """A resolved scenario plus which controllers fly it and for how many trials."""

    name: str
    scenario: Scenario
    model: QuadrotorParams  # the controllers' model of the vehicle
    controllers: tuple[str, ...]
    trials: int
    seed: int
    raw: dict[str, Any] = field(default_factory=dict)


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


def _finite_tree(value: Any, where: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where}: must be finite, got {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite_tree(v, f"{where}.{k}")
    if isinstance(value, list):
        for i, v in enumerate(value):
            _finite_tree(v, f"{where}[{i}]")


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


def parse_config(raw: dict[str, Any], name: str = "scenario") -> ExperimentConfig:
    """Validate a parsed TOML document into an :class:`ExperimentConfig`."""
    _check_keys(raw, "")
    _finite_tree(raw, "config")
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
            noise = make_measurement_noise(_table(raw, "noise"))
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith("noise") else f"noise.{msg}") from None

    grid_t = _table(raw, "grid")
    _check_keys(grid_t, "grid")
    try:
        grid = TimeGrid(_number(grid_t, "grid", "duration", 20.0),
                        _number(grid_t, "grid", "control_period", 0.01),
                        _int(grid_t, "grid", "plant_substeps", 10))
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"grid.{exc}") from None
    initial = grid_t.get("initial", "reference")
    if initial not in ("reference", "rest"):
        raise ConfigError(f"grid.initial: expected 'reference' or 'rest', got {initial!r}")

    b_t = _table(raw, "bounds")
    _check_keys(b_t, "bounds")
    floor = b_t.get("floor")
    if floor is not None:
        floor = _number(b_t, "bounds", "floor", 0.0)
    stop = b_t.get("stop_distance")
    if stop is not None:
        stop = _number(b_t, "bounds", "stop_distance", 0.0)
        if stop <= 0:
            raise ConfigError(f"bounds.stop_distance: must be > 0, got {stop}")
    bounds = SafetyBounds(_number(b_t, "bounds", "max_position_error", 10.0),
                          _number(b_t, "bounds", "max_tilt", 0.5 * math.pi), floor, stop)
    if bounds.max_position_error <= 0:
        raise ConfigError("bounds.max_position_error: must be > 0")

    exp_t = _table(raw, "experiment")
    _check_keys(exp_t, "experiment")
    trials = _int(exp_t, "experiment", "trials", 5)
    if trials < 1:
        raise ConfigError(f"experiment.trials: must be >= 1, got {trials}")
    controllers = exp_t.get("controllers", ["pid", "mpc", "mpc-ilc", "mpc-ilc-paper",
                                            "smc-ilc", "robust-ilc"])
    if not isinstance(controllers, list) or not controllers:
        raise ConfigError("experiment.controllers: expected a non-empty list of names")
    for c in controllers:
        if c not in CONTROLLERS:
            raise ConfigError(f"experiment.controllers: unknown controller {c!r}; choose from "
                              f"{', '.join(CONTROLLERS)}")
    seed = _int(exp_t, "experiment", "seed", 0)
    fault_specs = raw.get("faults", [])
    if not isinstance(fault_specs, list):
        raise ConfigError("faults: expected an array of tables ([[faults]])")
    try:
        faults = tuple(make_fault(f, f"faults[{i}]") if isinstance(f, dict) else
                       make_fault({}, f"faults[{i}]") for i, f in enumerate(fault_specs))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    scenario = Scenario(params=params, reference=reference, disturbance=disturbance, grid=grid,
                        initial=initial, noise=noise, bounds=bounds, faults=faults)
    return ExperimentConfig(name=str(raw.get("name", name)), scenario=scenario, model=model,
                            controllers=tuple(controllers), trials=trials, seed=seed, raw=raw)


def read_toml(path: str | Path, what: str = "") -> dict[str, Any]:
    """A TOML document; a missing, binary or broken file is a one-line ConfigError."""
    p = Path(path)
    where = f"{what}: {p}" if what else str(p)
    if not p.is_file():
        raise ConfigError(f"{where}: no such file")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not a text file") from None


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate a TOML scenario file."""
    return parse_config(read_toml(path), Path(path).stem)


