"""Many trials of a feedback controller, each flown entirely in compiled code.

:func:`simulate_batch` flies trials of a registered feedback controller (a
:class:`~quadilc.control.controllers.CascadeController`: ``"mpc"``, ``"pid"``, ``"smc"``) on a
:class:`~quadilc.sim.runner.Scenario`, optionally on several worker processes. Each trial is
one call of :func:`fly_cascade`, a numba kernel doing what
:func:`~quadilc.sim.runner.run_trial` and ``CascadeController.compute`` do per control period
(measurement noise, the compiled cascade step, the plant's RK4 period, the divergence and
crash checks, the diagnostics counts) with the same floating-point operations in the same
order, so every result is bit-identical to ``run_trial``'s for the same scenario and trial.

The MPC data (``AxisMPCData``) hold mutable work arrays, so a controller flies one trial at a
time; parallelism is across processes, each with its own controller, never threads.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np

from quadilc.control.base import ControlDiagnostics
from quadilc.control.cascade import (
    FLAG_BAD_MEASUREMENT,
    FLAG_QP_FAILED,
    FLAG_SATURATED,
    cascade_step,
)
from quadilc.control.controllers import CascadeController
from quadilc.plant.integrators import ActuatorModel, advance_period
from quadilc.plant.params import QuadrotorParams
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult
from quadilc.sim.runner import (
    Scenario,
    bound_violation,
    exit_kind,
    initial_rotor_forces,
    initial_state,
)

__all__ = ["STOP_CHECK", "STOP_COMMAND", "STOP_NONE", "fly_cascade", "simulate_batch"]

#: :func:`fly_cascade` return codes: flew to the end; the command was not finite; a state
#: may cross a safety bound (the caller decides with :func:`quadilc.sim.runner.bound_violation`).
STOP_NONE, STOP_COMMAND, STOP_CHECK = 0, 1, 2

#: Relative margin under the position-error bound at which the kernel hands the decision to
#: the caller: the kernel's norm (sequential sum of squares) may differ from
#: ``np.linalg.norm`` (BLAS ``ddot``) by a few ulp, so near the bound only the latter decides.
_POSITION_GUARD = 1e-12


@numba.njit(cache=True)
def fly_cascade(k0, x, rotor, cs, noise, steps, d_half, ref_pos, dt, n_sub, p, f_min, f_max,
                tau, error_guard, max_tilt, floor, ref_p, ref_v, ref_a, ref_att, kinds, model,
                pos_lim, att_lim, gains, pos_mpc, att_mpc, states, inputs, applied, u_bad,
                counts):  # type: ignore[no-untyped-def]
    """Fly control periods ``k0 .. N-1`` of one trial of a cascade controller (no feedforward).

    Per period ``k``: measure ``x + noise[k]``, ``cascade_step(steps[k], ...)`` (the
    controller's compiled step, feedforward zero), count its flags, stop on a non-finite
    command, else ``advance_period`` and check the new state.

    Args:
        k0: first control period to fly (0 for a new trial; k + 1 to resume after the caller
            cleared a :data:`STOP_CHECK` at period k).
        x: plant state (12,), updated in place; ``rotor`` (4,) rotor forces, N, likewise.
        cs: controller state (``CascadeController.new_state()``), updated in place.
        noise: measurement noise (N, 12), added to the state the controller sees.
        steps: (N,) int64, the controller's step index of each period
            (``round(t_k / control_period)``, what ``CascadeController.compute`` uses).
        d_half: disturbance at half plant steps (2 N n_sub + 1, 6), N and N·m.
        ref_pos: desired position at the control instants (N + 1, 3), m (for the bounds).
        dt, n_sub, p, f_min, f_max, tau: plant step (s), RK4 steps per period, parameter
            array, rotor limits (N) and lag (s), as ``ActuatorModel`` gives them.
        error_guard: position error, m, above which the state goes to the caller's check.
        max_tilt: |φ| or |θ| bound, rad; ``floor``: altitude bound, m (NaN: none).
        ref_p .. att_mpc: ``CascadeController.kernel_arguments(N)``.
        states: (N + 1, 12) log, rows k0 + 1 .. written; ``inputs``, ``applied`` (N, 4)
            commanded and applied inputs, rows k0 .. written.
        u_bad: (4,) receives the non-finite command on :data:`STOP_COMMAND`.
        counts: (4,) int64 accumulating [steps, qp failures, saturated steps, non-finite
            measurements] (``CascadeController.record``).

    Returns:
        (code, k): :data:`STOP_NONE` and N; :data:`STOP_COMMAND` and the period whose command
        was not finite; or :data:`STOP_CHECK` and the period after which the state is not
        finite or may cross a bound (``states[k + 1]`` and ``x`` hold it).
    """
    n = steps.shape[0]
    meas = np.empty(12)
    ff = np.zeros(3)
    u = np.empty(4)
    for k in range(k0, n):
        for i in range(12):
            meas[i] = x[i] + noise[k, i]
        flags = cascade_step(steps[k], meas, cs, ff, ref_p, ref_v, ref_a, ref_att, kinds, model,
                             pos_lim, att_lim, gains, pos_mpc, att_mpc, u)
        counts[0] += 1
        if flags & FLAG_QP_FAILED:
            counts[1] += 1
        if flags & FLAG_SATURATED:
            counts[2] += 1
        if flags & FLAG_BAD_MEASUREMENT:
            counts[3] += 1
        finite_u = True
        for i in range(4):
            if not math.isfinite(u[i]):
                finite_u = False
        if not finite_u:
            for i in range(4):
                u_bad[i] = u[i]
            return STOP_COMMAND, k
        for i in range(4):
            inputs[k, i] = u[i]
        a = advance_period(x, rotor, u, d_half[2 * k * n_sub: 2 * (k + 1) * n_sub + 1], dt,
                           n_sub, p, f_min, f_max, tau)
        finite_x = True
        for i in range(4):
            applied[k, i] = a[i]
        for i in range(12):
            states[k + 1, i] = x[i]
            if not math.isfinite(x[i]):
                finite_x = False
        if not finite_x:
            return STOP_CHECK, k
        e0 = x[0] - ref_pos[k + 1, 0]
        e1 = x[1] - ref_pos[k + 1, 1]
        e2 = x[2] - ref_pos[k + 1, 2]
        if (math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) > error_guard or abs(x[3]) > max_tilt
                or abs(x[4]) > max_tilt or x[2] < floor):
            return STOP_CHECK, k
    return STOP_NONE, n


@dataclass
class _Prepared:
    """What every trial of a scenario shares, computed once per process."""

    controller: CascadeController
    times: np.ndarray  # (N + 1,), s
    steps: np.ndarray  # (N,) int64
    ref_position: np.ndarray  # (N + 1, 3), m
    ref_yaw: np.ndarray  # (N + 1,), rad
    x0: np.ndarray  # (12,)
    rotor0: np.ndarray  # (4,), N
    actuator: ActuatorModel
    error_guard: float  # m
    floor: float  # m, NaN for none


def _prepare(scenario: Scenario, controller_name: str, model: QuadrotorParams) -> _Prepared:
    # local import: the registry imports the learning layer, which this module does not need
    from quadilc.experiments.registry import make_controller

    grid = scenario.grid
    ctrl = make_controller(controller_name, scenario.reference, model, grid.control_period,
                           grid.duration)
    if not isinstance(ctrl, CascadeController):
        raise ValueError(f"controller: {controller_name!r} is not a feedback (cascade) "
                         "controller; simulate_batch flies 'mpc', 'pid' or 'smc'")
    times = grid.times
    n = grid.steps
    steps = np.array([int(round(float(times[k]) / ctrl.control_period)) for k in range(n)],
                     dtype=np.int64)
    ref = scenario.reference.evaluate(times)
    x0 = initial_state(scenario.params, scenario.reference, scenario.initial)
    rotor0 = initial_rotor_forces(scenario.params, scenario.reference, x0, scenario.initial)
    bounds = scenario.bounds
    ctrl.kernel_arguments(n)  # tabulate the reference far enough once
    return _Prepared(
        controller=ctrl, times=times, steps=steps,
        ref_position=np.ascontiguousarray(ref.position, dtype=float),
        ref_yaw=np.asarray(ref.yaw, dtype=float), x0=x0, rotor0=rotor0,
        actuator=ActuatorModel(scenario.params),
        error_guard=float(bounds.position_limit) * (1.0 - _POSITION_GUARD),
        floor=math.nan if bounds.floor is None else float(bounds.floor))


def _fly(scenario: Scenario, prep: _Prepared, trial: int) -> TrialResult:
    """One trial with the prepared controller: what ``run_trial`` returns for it."""
    grid = scenario.grid
    n, n_sub, dt = grid.steps, grid.plant_substeps, grid.plant_dt
    times = prep.times
    d_half = np.ascontiguousarray(
        scenario.disturbance.realize(grid.half_step_times, trial), dtype=float)
    if d_half.shape != (2 * n * n_sub + 1, 6):
        raise ValueError(f"disturbance: realize() returned shape {d_half.shape}, "
                         f"expected {(2 * n * n_sub + 1, 6)}")
    noise = np.ascontiguousarray(
        scenario.noise.sample(n, trial) if scenario.noise is not None else np.zeros((n, 12)),
        dtype=float)
    act = prep.actuator
    bounds = scenario.bounds
    ctrl = prep.controller

    states = np.empty((n + 1, 12))
    inputs = np.empty((n, 4))
    applied = np.empty((n, 4))
    x = prep.x0.copy()
    rotor = prep.rotor0.copy()
    states[0] = x
    cs = ctrl.new_state()
    counts = np.zeros(4, dtype=np.int64)
    u_bad = np.zeros(4)
    args = ctrl.kernel_arguments(n)
    status = ExitStatus(ExitKind.COMPLETED)
    kept = n + 1
    k0 = 0
    while True:
        code, k = fly_cascade(  # type: ignore[call-arg]
            k0, x, rotor, cs, noise, prep.steps, d_half, prep.ref_position, dt, n_sub,
            act.params_array, act.f_min, act.f_max, act.tau, prep.error_guard,
            float(bounds.max_tilt), prep.floor, *args, states, inputs, applied, u_bad, counts)
        if code == STOP_NONE:
            break
        if code == STOP_COMMAND:
            status = ExitStatus(ExitKind.CRASHED, float(times[k]),
                                f"controller returned {u_bad.copy()!r}")
            kept = k + 1
            break
        reason = bound_violation(x, prep.ref_position[k + 1], bounds)
        if reason:
            kind = exit_kind(reason)
            status = ExitStatus(kind, float(times[k + 1]), reason)
            kept = k + 2 if np.all(np.isfinite(x)) else k + 1
            break
        k0 = k + 1  # within the guard margin but not beyond the bound: fly on
    m = kept
    diag = ControlDiagnostics(steps=int(counts[0]), qp_failures=int(counts[1]),
                              nonfinite_measurements=int(counts[3]),
                              saturated_steps=int(counts[2]))
    return TrialResult(
        times=times[:m].copy(), states=states[:m].copy(),
        reference=prep.ref_position[:m].copy(), reference_yaw=prep.ref_yaw[:m].copy(),
        inputs=inputs[:m - 1].copy(), applied_inputs=applied[:m - 1].copy(),
        disturbances=d_half[0:2 * n * n_sub:2 * n_sub][:m - 1].copy(),
        status=status, trial=trial, diagnostics=diag)


# ---- worker processes: the controller is built once per process, in the process
_WORKER: tuple[Scenario, _Prepared] | None = None


def _init_worker(scenario: Scenario, controller_name: str, model: QuadrotorParams) -> None:
    global _WORKER
    _WORKER = (scenario, _prepare(scenario, controller_name, model))


def _run_chunk(trials: list[int]) -> list[TrialResult]:
    if _WORKER is None:
        raise RuntimeError("simulate_batch worker was not initialized")
    scenario, prep = _WORKER
    return [_fly(scenario, prep, t) for t in trials]


def _chunks(trials: list[int], count: int) -> list[list[int]]:
    """``trials`` split in order into ``count`` nearly equal, non-empty runs."""
    count = max(1, min(count, len(trials)))
    size, extra = divmod(len(trials), count)
    out, start = [], 0
    for i in range(count):
        stop = start + size + (1 if i < extra else 0)
        out.append(trials[start:stop])
        start = stop
    return out


def simulate_batch(scenario: Scenario, controller_name: str, model: QuadrotorParams,
                   trials: Sequence[int], workers: int = 1, *,
                   start_method: str | None = None) -> list[TrialResult]:
    """Fly ``trials`` of a feedback controller on ``scenario``; results in ``trials`` order.

    Each result equals (bit for bit) ``run_trial(scenario, make_controller(controller_name,
    scenario.reference, model, grid.control_period, grid.duration), trial)``: same states,
    inputs, disturbances, truncation and status on divergence, and diagnostics. Trial ``i``
    sees ``scenario.disturbance.realize(grid.half_step_times, i)`` and
    ``scenario.noise.sample(N, i)``.

    Args:
        scenario: the flight; must be picklable when ``workers > 1`` (the library's are).
        controller_name: a registered feedback controller, ``"mpc"``, ``"pid"`` or ``"smc"``.
        model: the controller's model of the vehicle (may differ from ``scenario.params``).
        trials: trial indices (non-negative integers; repeats allowed).
        workers: processes; 1 flies in this process, more start a
            ``ProcessPoolExecutor`` whose workers each build the controller once and fly
            contiguous chunks of ``trials``.
        start_method: how the workers start, ``"spawn"``, ``"forkserver"`` or ``"fork"``
            (None: the platform's default). Everything a worker needs is passed by pickling,
            so every method gives the same results; ``"fork"`` starts fastest (~0.1 s vs
            ~1-2 s to import the package and load the compiled kernels afresh).

    Raises:
        ValueError: ``controller_name`` is not a feedback controller, ``workers`` < 1, or the
            disturbance has the wrong shape.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if scenario.faults:
        raise ValueError("faults: the batch kernel flies healthy vehicles; use run_trial")
    todo = [int(t) for t in trials]
    if not todo:
        return []
    if workers == 1:
        prep = _prepare(scenario, controller_name, model)
        return [_fly(scenario, prep, t) for t in todo]
    chunks = _chunks(todo, 4 * workers)  # several per worker, to balance uneven trials
    ctx = multiprocessing.get_context(start_method)
    with ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=ctx,
                             initializer=_init_worker,
                             initargs=(scenario, controller_name, model)) as pool:
        results: list[TrialResult] = []
        for part in pool.map(_run_chunk, chunks):
            results.extend(part)
    return results
