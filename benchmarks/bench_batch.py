"""Monte Carlo throughput: many rollouts of a 20 s ``mpc`` trial by ``simulate_batch``.

Paper lemniscate, 100 Hz control, 1 kHz RK4, the paper's disturbance plus a Dryden gust
(1 m/s, drawn per trial, so every rollout differs). ``--rollouts`` trials (default 1,000) in
jobs of 10 trials (each job builds its own controller in its worker) on ``--workers``
threads (``simulate_batch``'s default pool; ``--pool processes`` for worker processes); the
wall time includes starting the workers and collecting every result. The
peer, interleaved: the same kind of jobs flown in this process (``workers=1``), on a quarter of
the rollouts, scaled to the full count. Parallel efficiency = serial time / (workers × parallel
time); the CPU time of all processes beside it (serial CPU / parallel CPU bounds the efficiency
the pool's own overhead allows on idle cores), and where a serial rollout's time goes: its
inputs built in Python (``prepare``: the gust realized, what trials share copied; it holds
the GIL) against the whole rollout. One result is checked bit for bit against ``run_trial``.

``python benchmarks/bench_batch.py [--rollouts N] [--workers W] [--pool threads|processes]
[--repeats N] [--json PATH]``
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from _common import Timing, machine, paper_disturbance, parser, write_json

from quadilc.disturbances import DrydenGust, Sum
from quadilc.experiments.registry import ControllerFactory, make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.batch import BatchJob, simulate_batch
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, prepare, run_trial

PER_JOB = 10


def jobs_for(scenario: Scenario, factory: ControllerFactory, trials: range) -> list[BatchJob]:
    idx = list(trials)
    return [BatchJob(scenario, factory, tuple(idx[i:i + PER_JOB]))
            for i in range(0, len(idx), PER_JOB)]


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0], 2)
    p.add_argument("--rollouts", type=int, default=1_000, help="trials (default 1000)")
    p.add_argument("--workers", type=int, default=2, help="workers (default 2)")
    p.add_argument("--pool", choices=("threads", "processes"), default="threads",
                   help="what the workers are (default threads)")
    args = p.parse_args(argv)
    repeats = args.repeats
    if args.rollouts < 4 or args.workers < 2:
        raise SystemExit("--rollouts: at least 4; --workers: at least 2")
    print(f"({machine()})")
    params, ref = QuadrotorParams.paper(), Lemniscate()
    grid = TimeGrid(duration=20.0, control_period=0.01, plant_substeps=10)
    disturbance = Sum(parts=(paper_disturbance(),
                             DrydenGust(intensity=1.0, seed=1)))
    scenario = Scenario(params, ref, disturbance, grid)
    factory = ControllerFactory("mpc", ref, params, grid.control_period, grid.duration)
    first = run_trial(scenario, make_controller("mpc", ref, params, grid.control_period,
                                                grid.duration), 0)
    full = jobs_for(scenario, factory, range(args.rollouts))
    quarter = jobs_for(scenario, factory, range(args.rollouts // 4))
    scale = args.rollouts / (args.rollouts // 4)
    simulate_batch(quarter[:1])  # compile or load the kernels here
    par, ser, cpu_par, cpu_ser = [], [], [], []
    results = []
    for _ in range(repeats):
        c0, t0 = os.times(), time.perf_counter()
        batch = simulate_batch(full, workers=args.workers, pool=args.pool)
        results = [r for rs in batch for r in rs]
        par.append(time.perf_counter() - t0)
        c1 = os.times()
        cpu_par.append(c1.user + c1.system + c1.children_user + c1.children_system
                       - (c0.user + c0.system + c0.children_user + c0.children_system))
        t0 = time.perf_counter()
        simulate_batch(quarter, workers=1)
        ser.append(scale * (time.perf_counter() - t0))
        c2 = os.times()
        cpu_ser.append(scale * (c2.user + c2.system - c1.user - c1.system))
    preps = []
    for t in range(min(20, args.rollouts)):  # the Python part of a rollout
        t0 = time.perf_counter()
        prepare(scenario, t)
        preps.append(time.perf_counter() - t0)
    tprep = Timing("prepare", tuple(preps))
    tp, ts = Timing("parallel", tuple(par)), Timing("serial", tuple(ser))
    eff = [s / (args.workers * q) for s, q in zip(ser, par, strict=True)]
    completed = sum(r.status.ok for r in results)
    identical = bool(np.array_equal(results[0].states, first.states)
                     and np.array_equal(results[0].inputs, first.inputs))
    rmse = np.array([r.rmse_3d() for r in results])
    print(f"== batch: {args.rollouts} rollouts of a 20 s 'mpc' lemniscate trial (paper "
          f"disturbance + Dryden gust), jobs of {PER_JOB} ==")
    print(f"  simulate_batch, {args.workers} {args.pool}   {tp.text(1, 's')}  "
          f"({args.rollouts / tp.median:.1f} rollouts/s; target <= 10 s)")
    print(f"  simulate_batch, in this process {ts.text(1, 's')}  (a quarter, scaled; "
          f"{args.rollouts / ts.median:.1f} rollouts/s)")
    print(f"  parallel efficiency {100 * float(np.median(eff)):.0f} % "
          f"[{100 * min(eff):.0f}–{100 * max(eff):.0f}] (target >= 85 %)")
    cpu_eff = [s / q for s, q in zip(cpu_ser, cpu_par, strict=True)]
    print(f"  CPU time: parallel {np.median(cpu_par):.1f} s (all processes), serial "
          f"{np.median(cpu_ser):.1f} s -> the pool's own overhead leaves at most "
          f"{100 * float(np.median(cpu_eff)):.0f} % efficiency on idle cores")
    per_rollout = ts.median / args.rollouts
    print(f"  per serial rollout {1e3 * per_rollout:.2f} ms, of which its inputs built in Python "
          f"(prepare, holds the GIL) {tprep.text()} ({100 * tprep.median / per_rollout:.0f} %)")
    print(f"  completed {completed}/{args.rollouts}; 3-D RMSE median "
          f"{1e3 * float(np.median(rmse)):.2f} mm; trial 0 bit-identical to run_trial: "
          f"{identical}")
    write_json(args.json, {"rollouts": args.rollouts, "workers": args.workers, "pool": args.pool,
                           "parallel_s": tp.summary(), "serial_s": ts.summary(),
                           "efficiency": {"median": float(np.median(eff)), "min": min(eff),
                                          "max": max(eff)},
                           "prepare_s": tprep.summary(),
                           "cpu_parallel_s": cpu_par, "cpu_serial_s": cpu_ser,
                           "completed": completed, "bit_identical": identical})
    return 0


if __name__ == "__main__":
    sys.exit(main())
