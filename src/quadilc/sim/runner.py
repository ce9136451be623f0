"""Fly one trial of a controller on the plant over a fixed time grid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from quadilc.control.base import Controller
from quadilc.disturbances import Disturbance, MeasurementNoise, Zero
from quadilc.plant.flatness import thrust_and_attitude
from quadilc.plant.integrators import ActuatorModel, advance_period_with
from quadilc.plant.mixer import rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference
from quadilc.sim.faults import MEAS_HOLD, MEAS_NAN, Fault, schedule
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult

InitialCondition = Literal["reference", "rest"]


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

    @property
    def position_limit(self) -> float:
        """The smallest distance from the reference that ends a trial, m."""
        if self.stop_distance is None:
            return self.max_position_error
        return min(self.max_position_error, self.stop_distance)


@dataclass(frozen=True)
class Scenario:
    """Everything about a flight except the controller.

    Attributes:
        params: the true plant (controllers may hold a different model of it).
        reference: desired position and yaw.
        disturbance: external forces and torques acting on the plant.
        grid: time grid.
        initial: "reference" starts on the reference with the position, velocity, attitude
            and angular rates consistent with it; "rest" starts at the reference's first
            point, level and still.
        noise: measurement noise added to the state the controller sees.
        bounds: divergence and crash bounds.
        faults: events within the trial (:mod:`quadilc.sim.faults`).
    """

    params: QuadrotorParams
    reference: Reference
    disturbance: Disturbance = field(default_factory=Zero)
    grid: TimeGrid = field(default_factory=TimeGrid)
    initial: InitialCondition = "reference"
    noise: MeasurementNoise | None = None
    bounds: SafetyBounds = field(default_factory=SafetyBounds)
    faults: tuple[Fault, ...] = ()

    def __post_init__(self) -> None:
        if self.initial not in ("reference", "rest"):
            raise ValueError(f"initial: expected 'reference' or 'rest', got {self.initial!r}")


def initial_state(params: QuadrotorParams, reference: Reference, mode: InitialCondition,
                  t0: float = 0.0) -> np.ndarray:
    """The 12-state at ``t0``: on the reference (flat inversion, no disturbance) or at rest."""
    ref = reference.evaluate(t0)
    x = np.zeros(12)
    x[:3] = ref.position[0]
    x[5] = ref.yaw[0]
    if mode == "rest":
        return x
    x[6:9] = ref.velocity[0]
    h = 1e-5  # attitude rates by central difference of the exact inversion
    samples = reference.evaluate(np.array([t0 - h, t0, t0 + h]))
    _, phi, theta = thrust_and_attitude(samples.acceleration, samples.yaw, params.mass,
                                        params.gravity)
    x[3], x[4] = phi[1], theta[1]
    x[9] = (phi[2] - phi[0]) / (2 * h)
    x[10] = (theta[2] - theta[0]) / (2 * h)
    x[11] = ref.yaw_rate[0]
    return x


def initial_rotor_forces(params: QuadrotorParams, reference: Reference, state: np.ndarray,
                         mode: InitialCondition) -> np.ndarray:
    """Rotor forces (4,), N, that hold the initial state's thrust (level at rest)."""
    acc = np.zeros(3) if mode == "rest" else reference.evaluate(0.0).acceleration[0]
    thrust, _, _ = thrust_and_attitude(acc, state[5], params.mass, params.gravity)
    return rotor_forces(np.array([float(thrust), 0.0, 0.0, 0.0]), params)


def run_trial(scenario: Scenario, controller: Controller, trial: int = 0) -> TrialResult:
    """Fly one trial: reference → controller → plant ← disturbance, step by step.

    Calls ``controller.begin_trial()``, ``compute`` once per control period and
    ``end_trial()``. Stops early, with the status saying why, when the state stops being
    finite, a safety bound is crossed, or the controller returns a non-finite command.
    """
    params, grid = scenario.params, scenario.grid
    n, n_sub, dt = grid.steps, grid.plant_substeps, grid.plant_dt
    times = grid.times
    ref = scenario.reference.evaluate(times)
    d_half = np.ascontiguousarray(
        scenario.disturbance.realize(grid.half_step_times, trial), dtype=float)
    if d_half.shape != (2 * n * n_sub + 1, 6):
        raise ValueError(f"disturbance: realize() returned shape {d_half.shape}, "
                         f"expected {(2 * n * n_sub + 1, 6)}")
    noise = (scenario.noise.sample(n, trial) if scenario.noise is not None
             else np.zeros((n, 12)))
    act = ActuatorModel(params)
    bounds = scenario.bounds
    faults = schedule(scenario.faults, grid, act.f_max)
    if scenario.faults:
        d_half = d_half.copy()
        d_half[:, :3] += faults.extra_force
    delivered = np.full(12, np.nan)  # what the sensor last delivered

    states = np.empty((n + 1, 12))
    inputs = np.empty((n, 4))
    applied = np.empty((n, 4))
    x = initial_state(params, scenario.reference, scenario.initial)
    rotor = initial_rotor_forces(params, scenario.reference, x, scenario.initial)
    states[0] = x
    status = ExitStatus(ExitKind.COMPLETED)
    kept = n + 1  # state samples kept in the log: never a non-finite one
    controller.begin_trial()
    for k in range(n):
        t = float(times[k])
        mode = faults.measurement[k]
        if mode == MEAS_NAN:
            measured = np.full(12, np.nan)
        elif mode == MEAS_HOLD and np.all(np.isfinite(delivered)):
            measured = delivered.copy()
        else:
            measured = x + noise[k]
            delivered = measured
        u = np.asarray(controller.compute(t, measured), dtype=float)
        if u.shape != (4,) or not np.all(np.isfinite(u)):
            status = ExitStatus(ExitKind.CRASHED, t, f"controller returned {u!r}")
            kept = k + 1
            break
        inputs[k] = u
        applied[k] = advance_period_with(
            x, rotor, u, d_half[2 * k * n_sub: 2 * (k + 1) * n_sub + 1], dt, n_sub,
            act.params_array, act.f_min, faults.max_rotor_thrust[k], act.tau,
            faults.efficiency[k])
        states[k + 1] = x
        reason = bound_violation(x, ref.position[k + 1], bounds)
        if reason:
            kind = exit_kind(reason)
            status = ExitStatus(kind, float(times[k + 1]), reason)
            kept = k + 2 if np.all(np.isfinite(x)) else k + 1
            break
    controller.end_trial()
    m = kept
    return TrialResult(
        times=times[:m].copy(), states=states[:m].copy(), reference=ref.position[:m].copy(),
        reference_yaw=ref.yaw[:m].copy(), inputs=inputs[:m - 1].copy(),
        applied_inputs=applied[:m - 1].copy(),
        disturbances=d_half[0:2 * n * n_sub:2 * n_sub][:m - 1].copy(),
        status=status, trial=trial, diagnostics=controller.diagnostics,
        events=tuple(f.describe() for f in scenario.faults))


def bound_violation(x: np.ndarray, ref_pos: np.ndarray, bounds: SafetyBounds) -> str:
    """Why state ``x`` (12,) ends the trial against ``ref_pos`` (3,), or "" if it does not."""
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    err = float(np.linalg.norm(x[:3] - ref_pos))
    if bounds.stop_distance is not None and err > bounds.stop_distance:
        return f"safety stop: deviation {err:.3f} m > {bounds.stop_distance} m"
    if err > bounds.max_position_error:
        return f"position error {err:.2f} m > {bounds.max_position_error} m"
    if abs(x[3]) > bounds.max_tilt or abs(x[4]) > bounds.max_tilt:
        return f"tilt beyond {bounds.max_tilt:.2f} rad"
    if bounds.floor is not None and x[2] < bounds.floor:
        return f"below the floor z={bounds.floor} m"
    return ""


def exit_kind(reason: str) -> ExitKind:
    """How a trial ended, from :func:`bound_violation`'s reason."""
    if reason.startswith("safety stop"):
        return ExitKind.STOPPED
    return ExitKind.CRASHED if reason.startswith("below") else ExitKind.DIVERGED
