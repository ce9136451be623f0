"""Benchmarks against peers, measured in the same run and printed as ratios.

``python -m quadilc.bench sim|mpc|learning|all [--json PATH]`` (or ``quadilc bench ...``):

* ``sim``: a 20 s trial (100 Hz control, 1 kHz RK4, constant hover input) through
  :func:`quadilc.sim.runner.run_trial` vs scipy ``solve_ivp`` (RK45, rtol 1e-6) on the same
  vector field :meth:`quadilc.plant.dynamics.Quadrotor.derivatives`.
* ``mpc``: one sequence of the position MPC's own QPs (recorded along a flown lemniscate with
  the paper's disturbance, input bounds tightened so they are active on a good share of them),
  solved by the project's kernel, its Python wrapper, DAQP and OSQP; accuracy against an exact
  KKT check; and the cost of one full control step of the ``mpc`` controller.
* ``learning``: one norm-optimal learning update (linearization + Riccati sweep) for trials
  of 2,000, 20,000 and 200,000 samples: wall time and peak memory, growth per decade.

Every function returns a plain dict and prints a summary. DAQP and OSQP are the optional
``bench`` extra; when missing, that peer is reported unavailable and skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import os
import resource
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import numba
import numpy as np

from quadilc.control.base import ControlDiagnostics, step_controller
from quadilc.control.cascade import CS_POS
from quadilc.control.controllers import FeedbackController
from quadilc.control.mpc import build_axis_mpc, solve_axis_mpc
from quadilc.control.qp import QP_SOLVED, DenseQP, QPData, solve_qp_kernel
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import POSITION_MPC, ControllerFactory, make_controller
from quadilc.learning.controller import LearningController
from quadilc.learning.lifted import linearize_closed_loop, norm_optimal_step
from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.batch import BatchJob, simulate_batch
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

__all__ = ["bench_batch", "bench_learning", "bench_mpc", "bench_sim", "main"]

#: The paper's disturbance scaled to this vehicle: 0.027 on the forces, 0.002 on roll/pitch.
BENCH_DISTURBANCE_GAINS = (0.027, 0.027, 0.027, 0.002, 0.002, 0.0)


def _median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, list[float]]:
    """Median wall time (s) of ``fn()`` over ``repeats`` runs (after the caller's warm-up)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (file descriptor 1) inside the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else math.inf


# --------------------------------------------------------------------------------------- sim
class _ConstantInput:
    """The trivial controller: a constant input, following the Controller contract."""

    def __init__(self, u: np.ndarray, control_period: float):
        self.name = "constant"
        self.control_period = control_period
        self._u = np.asarray(u, dtype=float)
        self._diag = ControlDiagnostics()

    def begin_trial(self) -> None:
        self._diag = ControlDiagnostics()

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        self._diag.steps += 1
        return self._u

    def end_trial(self) -> None:
        """Nothing to learn."""

    @property
    def diagnostics(self) -> ControlDiagnostics:
        return self._diag


def bench_sim(repeats: int = 5, scipy_repeats: int = 3) -> dict[str, Any]:
    """A 20 s trial at 100 Hz control, 1 kHz RK4, vs scipy ``solve_ivp`` (RK45, rtol 1e-6).

    The scipy peer integrates the same constant input through ``Quadrotor.derivatives`` in two
    ways: one ``solve_ivp`` call per control period (what a Python simulator with a
    zero-order-hold controller must do; the headline peer) and one call over the whole
    horizon (the lower bound for scipy, possible only because the input is constant).
    """
    from scipy.integrate import solve_ivp

    params = QuadrotorParams.paper()
    grid = TimeGrid(duration=20.0, control_period=0.01, plant_substeps=10)
    quad = Quadrotor(params)
    u = quad.hover_input()
    # start on the moving reference (velocity, tilt and rates) so the flight is not an
    # equilibrium: with the hover input it drifts and tumbles, a real integration workload
    scenario = Scenario(params, Lemniscate(), grid=grid, initial="reference",
                        bounds=SafetyBounds(max_position_error=1e9, max_tilt=1e9))
    ctrl = _ConstantInput(u, grid.control_period)
    result = run_trial(scenario, ctrl)  # warm-up (compiles or loads the numba cache)
    if result.status.kind.name != "COMPLETED":
        raise RuntimeError(f"bench_sim: trial did not complete: {result.status}")
    t_quad, all_quad = _median_time(lambda: run_trial(scenario, ctrl), repeats)
    x0 = result.states[0].copy()

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return quad.derivatives(x, u)

    def scipy_per_period() -> np.ndarray:
        x = x0.copy()
        h = grid.control_period
        for k in range(grid.steps):
            sol = solve_ivp(rhs, (k * h, (k + 1) * h), x, method="RK45", rtol=1e-6)
            x = sol.y[:, -1]
        return x

    def scipy_whole() -> np.ndarray:
        sol = solve_ivp(rhs, (0.0, grid.duration), x0, method="RK45", rtol=1e-6)
        return np.asarray(sol.y[:, -1])

    x_per = scipy_per_period()  # warm-up, and the end state for the accuracy check
    t_per, _ = _median_time(scipy_per_period, scipy_repeats)
    x_whole = scipy_whole()
    t_whole, _ = _median_time(scipy_whole, scipy_repeats)
    end_diff = float(np.max(np.abs(result.states[-1] - x_per)))
    out = {
        "duration_s": grid.duration, "control_hz": 1.0 / grid.control_period,
        "plant_hz": 1.0 / grid.plant_dt, "steps": grid.steps,
        "quadilc_ms": 1e3 * t_quad, "quadilc_runs_ms": [1e3 * t for t in all_quad],
        "scipy_per_period_ms": 1e3 * t_per, "scipy_whole_horizon_ms": 1e3 * t_whole,
        "ratio_per_period": _ratio(t_per, t_quad), "ratio_whole_horizon": _ratio(t_whole, t_quad),
        "end_state_max_abs_diff": end_diff,
        "end_state_max_abs_diff_whole": float(np.max(np.abs(result.states[-1] - x_whole))),
        "target_ms": 50.0, "meets_target": bool(1e3 * t_quad <= 50.0),
    }
    print("== sim: 20 s trial, 100 Hz control, 1 kHz RK4, constant hover input ==")
    print(f"  quadilc run_trial                 {out['quadilc_ms']:9.2f} ms  (median of "
          f"{repeats}; target <= 50 ms: {'met' if out['meets_target'] else 'MISSED'})")
    print(f"  scipy solve_ivp RK45, per period  {out['scipy_per_period_ms']:9.2f} ms  "
          f"-> quadilc {out['ratio_per_period']:.0f}x faster")
    print(f"  scipy solve_ivp RK45, whole 20 s  {out['scipy_whole_horizon_ms']:9.2f} ms  "
          f"-> ratio {out['ratio_whole_horizon']:.2f} (scipy time / quadilc time)")
    print(f"  end-state max |diff| vs scipy: per period {end_diff:.2e}, whole horizon "
          f"{out['end_state_max_abs_diff_whole']:.2e}")
    return out


# ---------------------------------------------------------------------------------------- mpc
class _Recorder(NamedTuple):
    """What the ``mpc`` controller saw before each step of a flown trial."""

    states: np.ndarray  # (N, 12) measured
    cstates: np.ndarray  # (N, C) controller state


def _fly_mpc(duration: float) -> tuple[FeedbackController, _Recorder, Any, Scenario]:
    params = QuadrotorParams.paper()
    ref = Lemniscate()
    grid = TimeGrid(duration=duration, control_period=0.01, plant_substeps=10)
    # trial 1 of mpc-ilc is the mpc feedback alone, and its record keeps what it saw
    learner = make_controller("mpc-ilc", ref, params, grid.control_period, duration)
    assert isinstance(learner, LearningController)
    scenario = Scenario(params, ref, PaperDisturbance(gains=BENCH_DISTURBANCE_GAINS), grid)
    result = run_trial(scenario, learner)
    if result.status.kind.name != "COMPLETED" or learner.last_record is None:
        raise RuntimeError(f"mpc trial did not complete: {result.status}")
    rec = _Recorder(learner.last_record.states, learner.last_record.controller_states)
    return learner.feedback, rec, result, scenario


@numba.njit(cache=True)
def _solve_sequence(qp, fs, bs, zs, lams, statuses):  # type: ignore[no-untyped-def]
    z = np.zeros(fs.shape[1])
    for i in range(fs.shape[0]):
        statuses[i] = solve_qp_kernel(qp, fs[i], bs[i], z)
        zs[i] = z
        lams[i] = qp.lam


def _collect_qps(rec: _Recorder, result: Any, bound: float | None
                 ) -> tuple[Any, np.ndarray, np.ndarray, float]:
    """The position MPC's QPs along the recorded flight, with input bounds ``±bound``."""
    data = build_axis_mpc(POSITION_MPC, 0.01)
    p = POSITION_MPC.horizon
    n = rec.states.shape[0]
    times = result.times[:n]
    ahead = times[:, None] + POSITION_MPC.period * np.arange(p)[None, :]
    ref_ahead = Lemniscate().evaluate(ahead.reshape(-1))
    acc = ref_ahead.acceleration.reshape(n, p, 3)
    ref_now = Lemniscate().evaluate(times)
    err_p = rec.states[:, :3] - ref_now.position
    err_v = rec.states[:, 6:9] - ref_now.velocity
    lim = 1e6 if bound is None else bound
    fs, bs = [], []
    active = 0
    for k in range(n):
        for a in range(3):
            dhat = rec.cstates[k, CS_POS + 4 * a]
            ff = np.ascontiguousarray(acc[k, :, a])
            solved = solve_axis_mpc(data, err_p[k, a], err_v[k, a], ff, dhat, -lim, lim)
            if solved[1] == QP_SOLVED:
                fs.append(data.f.copy())
                bs.append(data.b.copy())
                active += int(data.qp.info[1] > 0)
    return data, np.array(fs), np.array(bs), active / max(len(fs), 1)


def _kkt(h: np.ndarray, a: np.ndarray, f: np.ndarray, b: np.ndarray, z: np.ndarray,
         lam: np.ndarray) -> float:
    """Worst KKT residual over a batch (rows of f, b, z, lam), scaled to the problem."""
    stat = z @ h.T + f + lam @ a
    slack = z @ a.T - b
    scale = 1.0 + np.max(np.abs(f)) + np.max(np.abs(b))
    return float(max(np.max(np.abs(stat)), np.max(np.maximum(slack, 0.0)),
                     np.max(np.maximum(-lam, 0.0)), np.max(np.abs(lam * slack))) / scale)


def bench_mpc(json_path: str | None = None, target_active: float = 0.25) -> dict[str, Any]:
    """The MPC's own QP sequence: project kernel vs DAQP vs OSQP, and one control step."""
    ctrl, rec, result, _ = _fly_mpc(20.0)
    # the tightest bound, from a ladder, that keeps every QP feasible and activates enough
    data, fs, bs, frac, bound = None, np.empty((0, 0)), np.empty((0, 0)), 0.0, 0.0
    natural = _collect_qps(rec, result, None)[3]
    for bound in (6.0, 4.0, 3.0, 2.5, 2.0, 1.5, 1.2, 1.0, 0.8):
        data, fs, bs, frac = _collect_qps(rec, result, bound)
        if frac >= target_active:
            break
    assert data is not None
    qp: QPData = data.qp
    count, nz = fs.shape
    a_mat = np.ascontiguousarray(qp.At.T)
    m = POSITION_MPC.control_horizon
    h = np.zeros((nz, nz))
    g = data.gamma
    h[:m, :m] = 2.0 * (g.T @ (data.q_diag[:, None] * g) + POSITION_MPC.r * np.eye(m))
    h[m, m] = 2.0 * POSITION_MPC.rho

    zs = np.zeros((count, nz))
    lams = np.zeros((count, a_mat.shape[0]))
    st = np.zeros(count, dtype=np.int64)
    _solve_sequence(qp, fs, bs, zs, lams, st)  # warm-up / compile
    reps = 20
    t_kernel, _ = _median_time(lambda: _solve_sequence(qp, fs, bs, zs, lams, st), reps)
    kernel_us = 1e6 * t_kernel / count
    solved = int(np.sum(st == QP_SOLVED))
    kkt_quadilc = _kkt(h, a_mat, fs, bs, zs, lams)

    dense = DenseQP(h, a_mat)

    def dense_loop() -> None:
        for i in range(count):
            dense.solve(fs[i], bs[i])

    dense_loop()
    t_dense, _ = _median_time(dense_loop, 5)
    dense_us = 1e6 * t_dense / count

    out: dict[str, Any] = {
        "qp_count": count, "n_variables": nz, "n_constraints": int(a_mat.shape[0]),
        "input_bound": bound, "active_fraction": frac, "active_fraction_unbounded_inputs": natural,
        "quadilc_qp_us": kernel_us, "quadilc_dense_python_us": dense_us,
        "quadilc_solved": solved, "quadilc_kkt_residual": kkt_quadilc,
    }

    # ---- DAQP, workspace kept
    z_ref = zs
    ref_name = "quadilc KKT check"
    try:
        import daqp
    except ImportError:
        print("  DAQP unavailable (pip install quadilc[bench]); skipped")
        daqp = None
    if daqp is not None:
        model = daqp.Model()
        model.setup(h, fs[0].copy(), a_mat, bs[0].copy())
        model.settings = {"primal_tol": 1e-10, "dual_tol": 1e-12}
        zd = np.zeros((count, nz))
        ld = np.zeros((count, a_mat.shape[0]))
        internal = [0.0]

        def daqp_loop() -> None:
            total = 0.0
            for i in range(count):
                model.update(f=fs[i], bupper=bs[i])
                x, _, flag, info = model.solve()
                zd[i] = x
                ld[i] = info["lam"]
                total += info["solve_time"]
            internal[0] = total

        daqp_loop()
        t_daqp, _ = _median_time(daqp_loop, 5)
        out["daqp_us"] = 1e6 * t_daqp / count
        out["daqp_internal_us"] = 1e6 * internal[0] / count
        out["daqp_kkt_residual"] = _kkt(h, a_mat, fs, bs, zd, ld)
        z_ref = zd
        ref_name = "DAQP (primal_tol 1e-10)"
    out["max_abs_diff"] = float(np.max(np.abs(zs - z_ref)))
    out["reference"] = ref_name

    # ---- OSQP, set up once, warm-started
    try:
        import osqp
        from scipy import sparse
    except ImportError:
        print("  OSQP unavailable (pip install quadilc[bench]); skipped")
        osqp = None
    if osqp is not None:
        prob = osqp.OSQP()
        lower = np.full(a_mat.shape[0], -np.inf)
        prob.setup(sparse.triu(sparse.csc_matrix(h), format="csc"), fs[0].copy(),
                   sparse.csc_matrix(a_mat), lower, bs[0].copy(), warm_starting=True,
                   eps_abs=1e-9, eps_rel=1e-9, polishing=True, verbose=False)
        zo = np.zeros((count, nz))
        osqp_internal = [0.0]

        def osqp_loop() -> None:
            total = 0.0
            for i in range(count):
                prob.update(q=fs[i], u=bs[i])
                res = prob.solve()
                zo[i] = res.x
                total += res.info.solve_time
            osqp_internal[0] = total

        with _quiet_stdout():  # OSQP 1.x prints "Polishing not needed" from C
            osqp_loop()
            t_osqp, _ = _median_time(osqp_loop, 3)
        out["osqp_us"] = 1e6 * t_osqp / count
        out["osqp_internal_us"] = 1e6 * osqp_internal[0] / count
        out["osqp_max_abs_diff"] = float(np.max(np.abs(zo - z_ref)))

    # ---- one full control step (6 axes, inversion, allocation), on the flown measurements
    state = ctrl.new_state()
    n = rec.states.shape[0]
    ff0, u = np.zeros(3), np.empty(4)
    for k in range(n):  # warm-up
        step_controller(ctrl.bundle, k, rec.states[k], state, ff0, u)
    step_times = np.empty(n)
    state = ctrl.new_state()
    clock = time.perf_counter_ns
    for k in range(n):
        meas = rec.states[k]
        t0 = clock()
        step_controller(ctrl.bundle, k, meas, state, ff0, u)
        step_times[k] = clock() - t0
    out["control_step_us"] = float(np.median(step_times) / 1e3)
    out["control_step_p99_us"] = float(np.percentile(step_times, 99) / 1e3)
    out["control_step_mean_us"] = float(np.mean(step_times) / 1e3)

    print(f"== mpc: {count} position-MPC QPs (n={nz}, m={a_mat.shape[0]}) from a 20 s "
          f"lemniscate flight, |input| <= {bound} m/s^2 ==")
    print(f"  bounds active on {100 * frac:.1f} % of QPs (no input bounds: "
          f"{100 * natural:.1f} %); solved {solved}/{count}")
    print(f"  quadilc solve_qp_kernel (njit loop) {kernel_us:8.3f} us/QP   KKT residual "
          f"{kkt_quadilc:.1e}")
    print(f"  quadilc DenseQP.solve (Python)      {dense_us:8.3f} us/QP   "
          f"({_ratio(dense_us, kernel_us):.1f}x kernel)")
    if "daqp_us" in out:
        print(f"  DAQP Model update+solve (Python)    {out['daqp_us']:8.3f} us/QP   "
              f"-> kernel {_ratio(out['daqp_us'], kernel_us):.1f}x faster; DAQP's own "
              f"solve_time {out['daqp_internal_us']:.3f} us -> "
              f"{_ratio(out['daqp_internal_us'], kernel_us):.2f}x")
    if "osqp_us" in out:
        print(f"  OSQP update+solve (Python)          {out['osqp_us']:8.3f} us/QP   "
              f"-> kernel {_ratio(out['osqp_us'], kernel_us):.0f}x faster; OSQP's own "
              f"solve_time {out['osqp_internal_us']:.3f} us -> "
              f"{_ratio(out['osqp_internal_us'], kernel_us):.1f}x; max |z - ref| "
              f"{out['osqp_max_abs_diff']:.1e}")
    print(f"  max |z_quadilc - z_ref| = {out['max_abs_diff']:.2e}  (reference: {ref_name})")
    print(f"  compiled control step ('mpc', all channels): median "
          f"{out['control_step_us']:.2f} us, p99 {out['control_step_p99_us']:.2f} us")
    if json_path:
        with open(json_path, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
        print(f"  wrote {json_path}")
    return out


# ----------------------------------------------------------------------------------- learning
def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_learning(lengths: tuple[int, ...] = (2_000, 20_000, 200_000)) -> dict[str, Any]:
    """One norm-optimal update (linearize_closed_loop + norm_optimal_step) per trial length.

    Each length is flown by the ``mpc`` controller (paper lemniscate and disturbance); the
    timed part is the update alone. Memory: tracemalloc peak of the update (numpy
    allocations, including the LTV model) and the growth of the process's peak RSS.
    """
    rows = []
    warmed = False
    for n in lengths:
        ctrl, rec, result, _ = _fly_mpc(n * 0.01)
        ref_p = result.reference
        err = np.empty((n + 1, 3))
        err[:n] = ref_p[:n] - rec.states[:, :3]
        err[n] = err[n - 1]
        ff = np.zeros((n, 3))
        if not warmed:  # compile / load cache on a short piece
            small = linearize_closed_loop(ctrl, rec.states[:10], rec.cstates[:10], ff[:10])
            norm_optimal_step(small, err[:11])
            warmed = True
        gc.collect()
        rss0 = _maxrss_mb()
        tracemalloc.start()
        t0 = time.perf_counter()
        model = linearize_closed_loop(ctrl, rec.states, rec.cstates, ff)
        t1 = time.perf_counter()
        delta = norm_optimal_step(model, err)
        t2 = time.perf_counter()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append({
            "samples": n, "duration_s": n * 0.01, "linearize_s": t1 - t0,
            "riccati_s": t2 - t1, "total_s": t2 - t0, "peak_traced_mb": peak / 2**20,
            "model_mb": (model.a.nbytes + model.b.nbytes) / 2**20,
            "maxrss_growth_mb": _maxrss_mb() - rss0,
            "finite": bool(np.all(np.isfinite(delta))),
        })
        del model, delta, ctrl, rec, result
        gc.collect()
    for prev, row in zip(rows, rows[1:], strict=False):
        decades = math.log10(row["samples"] / prev["samples"])
        row["time_growth_per_decade"] = (row["total_s"] / prev["total_s"]) ** (1 / decades)
        row["memory_growth_per_decade"] = (
            row["peak_traced_mb"] / prev["peak_traced_mb"]) ** (1 / decades)
    print("== learning: one norm-optimal update (linearize + Riccati), mpc on the lemniscate ==")
    print(f"  {'samples':>8} {'linearize s':>12} {'riccati s':>10} {'total s':>9} "
          f"{'peak MB':>9} {'model MB':>9} {'x time/dec':>11} {'x mem/dec':>10}")
    for row in rows:
        tg = row.get("time_growth_per_decade")
        mg = row.get("memory_growth_per_decade")
        print(f"  {row['samples']:>8d} {row['linearize_s']:>12.3f} {row['riccati_s']:>10.3f} "
              f"{row['total_s']:>9.3f} {row['peak_traced_mb']:>9.1f} {row['model_mb']:>9.1f} "
              f"{'-' if tg is None else f'{tg:.2f}':>11} "
              f"{'-' if mg is None else f'{mg:.2f}':>10}")
    print("  (linear scaling = x10.0 per decade)")
    return {"rows": rows}


# -------------------------------------------------------------------------------------- batch
#: Rollouts of ``bench batch`` (``--rollouts N`` overrides).
BATCH_ROLLOUTS = 1_000


def bench_batch(rollouts: int = BATCH_ROLLOUTS, workers: int = 2, repeats: int = 3
                ) -> dict[str, Any]:
    """Monte Carlo throughput: ``rollouts`` 20 s ``mpc`` trials by :func:`simulate_batch`.

    Paper lemniscate, 100 Hz control, 1 kHz RK4, the paper's disturbance plus a Dryden gust
    (intensity 1 m/s, drawn per trial, so every rollout differs), on ``workers`` processes.
    The wall time includes starting the workers and building a controller in each. Peers,
    measured in the same run: one trial through :func:`run_trial` (the Python loop) and one
    compiled rollout of the batch kernel in this process, each the median of ``repeats``.
    """
    from quadilc.disturbances import DrydenGust, Sum
    if rollouts < 1:
        raise ValueError(f"rollouts: expected a positive integer, got {rollouts}")
    params = QuadrotorParams.paper()
    grid = TimeGrid(duration=20.0, control_period=0.01, plant_substeps=10)
    disturbance = Sum(parts=(PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 2 + (0.00011,)),
                             DrydenGust(intensity=1.0, seed=1)))
    scenario = Scenario(params, Lemniscate(), disturbance, grid)

    ctrl = make_controller("mpc", scenario.reference, params, grid.control_period,
                           grid.duration)
    first = run_trial(scenario, ctrl, 0)  # warm-up (compiles or loads the numba cache)
    t_loop, _ = _median_time(lambda: run_trial(scenario, ctrl, 0), repeats)
    t_kernel = t_loop  # run_trial flies a compiled controller in one kernel
    t_realize, _ = _median_time(lambda: disturbance.realize(grid.half_step_times, 0), repeats)

    factory = ControllerFactory("mpc", scenario.reference, params, grid.control_period,
                                grid.duration)
    chunks = np.array_split(np.arange(rollouts), 4 * workers)
    jobs = [BatchJob(scenario, factory, tuple(int(t) for t in c)) for c in chunks if c.size]
    t0 = time.perf_counter()
    results = [r for rs in simulate_batch(jobs, workers=workers) for r in rs]
    t_batch = time.perf_counter() - t0
    completed = sum(r.status.ok for r in results)
    rmse = np.array([r.rmse_3d() for r in results])
    identical = bool(np.array_equal(results[0].states, first.states))
    del results

    rate = rollouts / t_batch
    out: dict[str, Any] = {
        "rollouts": rollouts, "workers": workers, "trial_duration_s": grid.duration,
        "batch_wall_s": t_batch, "batch_rollouts_per_s": rate,
        "run_trial_s": t_loop, "kernel_rollout_s": t_kernel, "disturbance_realize_s": t_realize,
        "run_trial_rollouts_per_s": 1.0 / t_loop, "kernel_rollouts_per_s": 1.0 / t_kernel,
        "kernel_vs_run_trial": _ratio(t_loop, t_kernel),
        "batch_vs_run_trial": rate * t_loop, "batch_vs_one_kernel": rate * t_kernel,
        "parallel_efficiency": rate * t_kernel / workers,
        "completed": completed, "rmse_3d_median_m": float(np.median(rmse)),
        "rmse_3d_spread_m": float(np.max(rmse) - np.min(rmse)),
        "bit_identical_to_run_trial": bool(identical),
    }
    print(f"== batch: {rollouts} rollouts of a 20 s 'mpc' lemniscate trial (paper disturbance "
          f"+ Dryden gust), {workers} workers, {os.cpu_count()} CPUs ==")
    print(f"  run_trial (Python loop)     {1e3 * t_loop:9.1f} ms/trial  "
          f"{1.0 / t_loop:8.1f} rollouts/s")
    print(f"  batch kernel, one rollout   {1e3 * t_kernel:9.1f} ms/trial  "
          f"{1.0 / t_kernel:8.1f} rollouts/s  ({out['kernel_vs_run_trial']:.1f}x run_trial)")
    print(f"    (both include realizing the disturbance: {1e3 * t_realize:.1f} ms/trial)")
    print(f"  simulate_batch, {workers} workers   {t_batch:9.2f} s wall    {rate:8.1f} rollouts/s"
          f"  ({out['batch_vs_run_trial']:.1f}x run_trial, {out['batch_vs_one_kernel']:.2f}x "
          f"one kernel rollout; parallel efficiency {100 * out['parallel_efficiency']:.0f} %)")
    print(f"  completed {completed}/{rollouts}; 3-D RMSE median {1e3 * out['rmse_3d_median_m']:.2f}"
          f" mm, spread {1e3 * out['rmse_3d_spread_m']:.2f} mm; kernel bit-identical to "
          f"run_trial: {identical}")
    return out


# --------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """``bench sim|mpc|learning|batch|all [--json PATH] [--rollouts N]``; the exit code."""
    parser = argparse.ArgumentParser(prog="quadilc bench", description=__doc__.split("\n")[0])
    parser.add_argument("which", choices=("sim", "mpc", "learning", "batch", "all"))
    parser.add_argument("--rollouts", type=int, default=BATCH_ROLLOUTS, metavar="N",
                        help=f"rollouts of 'batch' (default {BATCH_ROLLOUTS})")
    parser.add_argument("--json", metavar="PATH", default=None,
                        help="write the results as JSON (for 'mpc': the MPC results; for "
                             "'all': every benchmark under its name)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    results: dict[str, Any] = {}
    if args.which in ("sim", "all"):
        results["sim"] = bench_sim()
    if args.which in ("mpc", "all"):
        results["mpc"] = bench_mpc(args.json if args.which == "mpc" else None)
    if args.which in ("learning", "all"):
        results["learning"] = bench_learning()
    if args.which in ("batch", "all"):
        results["batch"] = bench_batch(args.rollouts)
    if args.json and args.which != "mpc":
        payload = results if args.which == "all" else results[args.which]
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(payload, fh, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
