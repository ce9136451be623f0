"""The cost of one full control step of ``mpc`` (3 position and 3 attitude MPCs, the exact
inversion, the allocation), compiled and called from Python, against the QP part alone of a
Python MPC step that uses DAQP (the floor of any Python implementation of this controller).

The steps replay a flown 20 s lemniscate trial (paper disturbance): before each step the
controller state is reset to the one recorded there, so every step sees what it saw in flight.

* compiled loop: each step timed inside the compiled loop by the CPU's cycle counter, the
  median over the trial;
* ``compute()`` from Python: the median of single calls, timed around each call, over the trial;
* peer: six QPs of the same shape (the flight's own position-MPC QPs, in flight order) solved
  by DAQP from Python (``update`` + ``solve``), per step: the QP part alone of a Python step.

``python benchmarks/bench_step.py [--repeats N] [--json PATH]``
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np
from _common import (
    Timing,
    cycles,
    cycles_per_second,
    machine,
    paper_disturbance,
    parser,
    ratio,
    write_json,
)

from quadilc.control.base import controller_step
from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial


@numba.njit(cache=True)
def replay(bundle, states, cstates, ffs, cs, u, ticks):  # type: ignore[no-untyped-def]
    """Every step from its recorded controller state; ticks[k]: the cycles of step k."""
    flags = 0
    for k in range(states.shape[0]):
        for i in range(cs.shape[0]):
            cs[i] = cstates[k, i]
        c0 = cycles()
        flags |= controller_step(bundle, k, states[k], cs, ffs[k], u)
        ticks[k] = cycles() - c0
    return flags


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__.splitlines()[0], 5).parse_args(argv)
    repeats = args.repeats
    print(f"({machine()})")
    params, ref, grid = QuadrotorParams.paper(), Lemniscate(), TimeGrid(20.0, 0.01, 10)
    learner = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    assert isinstance(learner, LearningController)
    run_trial(Scenario(params, ref, paper_disturbance(), grid), learner)
    rec = learner.last_record
    assert rec is not None
    ctrl = learner.feedback
    n = rec.steps
    states = np.ascontiguousarray(rec.states)
    cstates = np.ascontiguousarray(rec.controller_states)
    ffs = np.zeros((n, ctrl.feedforward_size))
    cs, u, ticks = ctrl.new_state(), np.empty(4), np.zeros(n, dtype=np.int64)
    replay(ctrl.bundle, states, cstates, ffs, cs, u, ticks)  # compile or load
    hz = cycles_per_second()

    def compiled() -> list[float]:
        replay(ctrl.bundle, states, cstates, ffs, cs, u, ticks)
        return list(ticks / hz)

    def from_python() -> list[float]:
        out = []
        ctrl.begin_trial()
        for k in range(n):
            ctrl.state[:] = cstates[k]
            x = states[k]
            t0 = time.perf_counter()
            ctrl.compute(k * grid.control_period, x)
            out.append(time.perf_counter() - t0)
        ctrl.end_trial()
        return out

    daqp_step = None
    try:
        import daqp
    except ImportError:
        print("  DAQP unavailable (pip install quadilc[bench]); peer skipped")
    else:
        # six of the flight's own position-MPC QPs per step (the controller's QPs have the
        # same shape in every loop), solved in flight order
        from bench_mpc import record_qps
        qp, fs, bs, _ = record_qps(None)
        h = np.linalg.inv(qp.Hinv)
        model = daqp.Model()
        model.setup(0.5 * (h + h.T), fs[0].copy(), np.ascontiguousarray(qp.At.T), bs[0].copy())
        count = fs.shape[0]

        def daqp_step() -> list[float]:
            out = []
            for k in range(n):
                t0 = time.perf_counter()
                for j in range(6):
                    i = (6 * k + j) % count
                    model.update(f=fs[i], bupper=bs[i])
                    model.solve()
                out.append(time.perf_counter() - t0)
            return out

    runs: dict[str, list[float]] = {"compiled": [], "python": [], "daqp": []}
    compiled(), from_python()
    if daqp_step is not None:
        daqp_step()
    for _ in range(repeats):  # interleaved; each repeat's figure is its median step
        runs["compiled"].append(float(np.median(compiled())))
        runs["python"].append(float(np.median(from_python())))
        if daqp_step is not None:
            runs["daqp"].append(float(np.median(daqp_step())))
    t = {k: Timing(k, tuple(v)) for k, v in runs.items() if v}
    print("== control step: 'mpc' (3 position + 3 attitude MPCs, inversion, allocation), "
          "replayed on a flown 20 s lemniscate ==")
    print(f"  compiled loop (median step)               {t['compiled'].text(1e6, 'us')}"
          "  (target <= 5 us)")
    print(f"  compute() from Python                     {t['python'].text(1e6, 'us')}"
          "  (target <= 15 us)")
    res: dict[str, object] = {"compiled_us": t["compiled"].summary(1e6),
                              "compute_us": t["python"].summary(1e6)}
    if "daqp" in t:
        r_c, r_p = ratio(t["daqp"], t["compiled"]), ratio(t["daqp"], t["python"])
        print(f"  peer: its 6 QPs by DAQP from Python       {t['daqp'].text(1e6, 'us')}"
              f"  -> compiled step {r_c.text()}, compute() {r_p.text()} faster")
        res.update(daqp_qps_us=t["daqp"].summary(1e6), daqp_over_compiled=r_c.summary(),
                   daqp_over_compute=r_p.summary())
    write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
