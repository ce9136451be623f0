"""Simulation speed: a 20 s trial (100 Hz control, 1 kHz RK4) against its peers, same run.

1. The simulator alone: a trivial Python controller holding the hover input, flown by
   ``run_trial`` from the moving lemniscate start (so the vehicle drifts and tumbles: a real
   integration workload), against scipy ``solve_ivp`` (RK45, rtol 1e-6) on the same vector
   field ``Quadrotor.derivatives`` in two ways, both reported:

   * restarted every control period (2,000 calls): what a Python simulator with a
     zero-order-hold controller must do, and the like-for-like peer;
   * one call over the whole 20 s: possible only because this input is constant, so it is
     scipy's lower bound, not a closed-loop simulation.

2. A closed-loop trial: the ``mpc`` controller with the paper's disturbance, flown by
   ``run_trial`` (the whole trial in compiled code) against the same controller flown
   through its ``compute()`` from the Python loop (what a user's own simulator does).

3. ``quadilc reproduce`` end to end (a fresh process each time, warm kernel cache: imports,
   30 trials, learning updates, tables, results and figures written), against its target of
   5 s; with the CPU time of the process and its children beside it (what an idle machine
   would need at most). ``--no-reproduce`` skips it.

``python benchmarks/bench_sim.py [--repeats N] [--no-reproduce] [--json PATH]``
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import (
    Ratio,
    Timing,
    interleaved,
    machine,
    paper_disturbance,
    parser,
    ratio,
    write_json,
)
from scipy.integrate import solve_ivp

from quadilc.control.base import ControlDiagnostics, Controller
from quadilc.experiments.registry import make_controller
from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

GRID = TimeGrid(duration=20.0, control_period=0.01, plant_substeps=10)


class ConstantInput:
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


class PythonLoop:
    """A controller seen through the contract alone, so ``run_trial`` calls its ``compute``
    once per period from Python (as a user's own simulator would)."""

    def __init__(self, inner: Controller):
        self.inner = inner
        self.name = inner.name
        self.control_period = inner.control_period
        self.reference = getattr(inner, "reference", None)
        self.steps = getattr(inner, "steps", None)

    def begin_trial(self) -> None:
        self.inner.begin_trial()

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        return self.inner.compute(t, state)

    def end_trial(self) -> None:
        self.inner.end_trial()

    @property
    def diagnostics(self) -> ControlDiagnostics:
        return self.inner.diagnostics


def simulator(repeats: int) -> dict[str, object]:
    params = QuadrotorParams.paper()
    quad = Quadrotor(params)
    u = quad.hover_input()
    scenario = Scenario(params, Lemniscate(), grid=GRID, initial="reference",
                        bounds=SafetyBounds(max_position_error=1e9, max_tilt=1e9))
    ctrl = ConstantInput(u, GRID.control_period)
    result = run_trial(scenario, ctrl)
    if not result.status.ok:
        raise SystemExit(f"bench_sim: the trial did not complete: {result.status}")
    x0 = result.states[0].copy()

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return quad.derivatives(x, u)

    def per_period() -> np.ndarray:
        x = x0.copy()
        h = GRID.control_period
        for k in range(GRID.steps):
            x = solve_ivp(rhs, (k * h, (k + 1) * h), x, method="RK45", rtol=1e-6).y[:, -1]
        return x

    def whole() -> np.ndarray:
        return np.asarray(solve_ivp(rhs, (0.0, GRID.duration), x0, method="RK45",
                                    rtol=1e-6).y[:, -1])

    t = interleaved({"quadilc": lambda: run_trial(scenario, ctrl), "per_period": per_period,
                     "whole": whole}, repeats)
    diff_per = float(np.max(np.abs(result.states[-1] - per_period())))
    diff_whole = float(np.max(np.abs(result.states[-1] - whole())))
    r_per, r_whole = ratio(t["per_period"], t["quadilc"]), ratio(t["whole"], t["quadilc"])
    print("== sim: 20 s trial, 100 Hz control, 1 kHz RK4, a Python controller holding the "
          "hover input ==")
    print(f"  quadilc run_trial                       {t['quadilc'].text()}")
    print(f"  scipy solve_ivp RK45 restarted per period {t['per_period'].text(digits=0)}"
          f"  -> quadilc {r_per.text()} faster")
    print(f"  scipy solve_ivp RK45, one call for 20 s   {t['whole'].text()}"
          f"  -> scipy/quadilc {r_whole.text()} (constant input only: scipy's lower bound)")
    print(f"  end state max |diff| vs scipy: per period {diff_per:.1e}, whole {diff_whole:.1e}")
    return {"quadilc_s": t["quadilc"].summary(), "scipy_per_period_s": t["per_period"].summary(),
            "scipy_whole_horizon_s": t["whole"].summary(), "ratio_per_period": r_per.summary(),
            "ratio_whole_horizon": r_whole.summary(), "end_state_diff_per_period": diff_per,
            "end_state_diff_whole_horizon": diff_whole}


def closed_loop(repeats: int) -> dict[str, object]:
    params = QuadrotorParams.paper()
    scenario = Scenario(params, Lemniscate(), paper_disturbance(), GRID)
    compiled = make_controller("mpc", scenario.reference, params, GRID.control_period,
                               GRID.duration)
    python = PythonLoop(make_controller("mpc", scenario.reference, params,
                                        GRID.control_period, GRID.duration))
    a, b = run_trial(scenario, compiled), run_trial(scenario, python)
    same = bool(np.array_equal(a.states, b.states) and np.array_equal(a.inputs, b.inputs))
    t = interleaved({"compiled": lambda: run_trial(scenario, compiled),
                     "python": lambda: run_trial(scenario, python)}, repeats)
    r = ratio(t["python"], t["compiled"])
    # the CPU time of this thread alone: on a shared machine the wall time also counts the
    # time other processes held the core, the CPU time is what the trial itself needs
    cpu = []
    for _ in range(repeats):
        c0 = time.thread_time()
        run_trial(scenario, compiled)
        cpu.append(time.thread_time() - c0)
    c = Timing("compiled_cpu", tuple(cpu))
    print("== sim: 20 s closed-loop trial, 'mpc' (6 axis MPCs) with the paper's disturbance ==")
    print(f"  run_trial, compiled loop                {t['compiled'].text()}  (target <= 10 ms)"
          f"; its CPU time {c.text()}")
    print(f"  run_trial, compute() from Python        {t['python'].text()}"
          f"  -> compiled {r.text()} faster; bit-identical: {same}")
    return {"compiled_s": t["compiled"].summary(), "compiled_cpu_s": c.summary(),
            "python_loop_s": t["python"].summary(), "ratio": r.summary(),
            "bit_identical": same}


def reproduce(repeats: int) -> dict[str, object]:
    """Wall and CPU time of ``quadilc reproduce`` in a fresh process, warm cache."""
    wall, cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats + 1):  # the first one warms the cache (and is not counted)
            out = Path(tmp) / f"r{i}"
            c0, t0 = os.times(), time.perf_counter()
            subprocess.run([sys.executable, "-m", "quadilc", "reproduce", "--out", str(out)],
                           check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            t1, c1 = time.perf_counter(), os.times()
            if i:
                wall.append(t1 - t0)
                cpu.append(c1.children_user + c1.children_system
                           - c0.children_user - c0.children_system)
    w = Timing("reproduce", tuple(wall))
    r = Ratio(tuple(5.0 / x for x in wall))
    print(f"  quadilc reproduce, warm  {w.text(1, 's', 2)}  (CPU {np.median(cpu):.2f} s)  "
          f"target 5 s / reproduce {r.text()}  (target >= 1)")
    return {"wall_s": w.summary(), "cpu_s": cpu, "target_over_wall": r.summary()}


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0], 5)
    p.add_argument("--no-reproduce", action="store_true", help="skip quadilc reproduce")
    args = p.parse_args(argv)
    repeats = args.repeats
    print(f"({machine()})")
    out = {"simulator": simulator(repeats), "closed_loop": closed_loop(repeats)}
    if not args.no_reproduce:
        print("== quadilc reproduce, a fresh process each time (warm kernel cache) ==")
        out["reproduce"] = reproduce(max(1, repeats // 2))
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
