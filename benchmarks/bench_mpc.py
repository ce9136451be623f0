"""The MPC's own QPs: quadilc's dual active-set kernel against DAQP (and OSQP), same run.

The ``mpc`` controller flies the paper lemniscate for 20 s with the paper's disturbance; along
the recorded errors and disturbance estimates, each position axis's QP (p = 10, M = 5: 6
variables, 31 rows) is rebuilt with ``solve_axis_mpc`` in time order, axis by axis (the
order a receding-horizon controller solves them in), and its data ``(f, b)`` kept. Flown
unbounded, none of these QPs has an active bound, so the loosest symmetric acceleration bound
from a ladder that activates bounds on >= 25 % of them is used.

Timed, interleaved, each solve on its own: ``solve_qp_kernel`` from a compiled loop, cold and
warm started (the CPU's cycle counter around each call); DAQP's own C ``solve_time`` of each
solve (its Python wrapper's wall time is printed too) and OSQP's. A figure is the mean time per
QP over the sequence without its slowest 1 % (preemptions: the same rule for every solver),
median and range over the repeats. Exactness: the worst KKT residual of every solution, and
the largest difference from DAQP's.

``python benchmarks/bench_mpc.py [--repeats N] [--json PATH]``; DAQP and OSQP are the
``bench`` extra (``pip install quadilc[bench]``), skipped when missing.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator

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

from quadilc.control.cascade import CS_POS
from quadilc.control.loop_laws import AXIS_SLOTS
from quadilc.control.mpc import build_axis_mpc, solve_axis_mpc
from quadilc.control.qp import QP_SOLVED, QPData, setup_qp, solve_qp_kernel
from quadilc.experiments.registry import POSITION_MPC, make_controller
from quadilc.learning.controller import LearningController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial


@numba.njit(cache=True)
def solve_sequence(qp, fs, bs, zs, lams, statuses, ticks):  # type: ignore[no-untyped-def]
    """Solve QP i with data (fs[i], bs[i]) for every i, in order; ticks[i]: its cycles."""
    z = np.zeros(fs.shape[1])
    for i in range(fs.shape[0]):
        c0 = cycles()
        statuses[i] = solve_qp_kernel(qp, fs[i], bs[i], z)
        ticks[i] = cycles() - c0
        zs[i] = z
        lams[i] = qp.lam


def per_qp(seconds: np.ndarray) -> float:
    """Mean time per QP of one pass, without its slowest 1 % (preemptions on a shared
    machine; the same rule for every solver)."""
    keep = np.sort(seconds)[: max(1, int(0.99 * seconds.size))]
    return float(np.mean(keep))


def record_qps(bound: float | None) -> tuple[QPData, np.ndarray, np.ndarray, float]:
    """The position MPC's QPs along a flown trial (input bounds ``±bound``), axis by axis."""
    params = QuadrotorParams.paper()
    ref = Lemniscate()
    grid = TimeGrid(20.0, 0.01, 10)
    learner = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    assert isinstance(learner, LearningController)
    # the first trial of a learning controller is its feedback alone, and it keeps a record
    result = run_trial(Scenario(params, ref, paper_disturbance(), grid),
                       learner)
    rec = learner.last_record
    if rec is None or not result.status.ok:
        raise SystemExit(f"bench_mpc: the trial did not complete: {result.status}")
    data = build_axis_mpc(POSITION_MPC, grid.control_period)
    p, n = POSITION_MPC.horizon, rec.steps
    ahead = result.times[:n, None] + POSITION_MPC.period * np.arange(p)[None, :]
    acc = ref.evaluate(ahead.reshape(-1)).acceleration.reshape(n, p, 3)
    now = ref.evaluate(result.times[:n])
    err_p, err_v = rec.states[:, :3] - now.position, rec.states[:, 6:9] - now.velocity
    lim = 1e6 if bound is None else bound
    fs, bs, active = [], [], 0
    for a in range(3):
        for k in range(n):
            dhat = rec.controller_states[k, CS_POS + AXIS_SLOTS * a]
            _, status = solve_axis_mpc(data, err_p[k, a], err_v[k, a],
                                       np.ascontiguousarray(acc[k, :, a]), dhat, -lim, lim)
            if status == QP_SOLVED:
                fs.append(data.f.copy())
                bs.append(data.b.copy())
                active += int(data.qp.info[1] > 0)
    return data.qp, np.array(fs), np.array(bs), active / max(len(fs), 1)


def kkt(h: np.ndarray, a: np.ndarray, f: np.ndarray, b: np.ndarray, z: np.ndarray,
        lam: np.ndarray) -> float:
    """Worst KKT residual over the sequence, relative to the data's scale."""
    stat = z @ h.T + f + lam @ a
    slack = z @ a.T - b
    scale = 1.0 + np.max(np.abs(f)) + np.max(np.abs(b))
    return float(max(np.max(np.abs(stat)), np.max(np.maximum(slack, 0.0)),
                     np.max(np.maximum(-lam, 0.0)), np.max(np.abs(lam * slack))) / scale)


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (OSQP prints from C)."""
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__.splitlines()[0], 7).parse_args(argv)
    repeats = args.repeats
    print(f"({machine()})")
    natural = record_qps(None)[3]
    for bound in (6.0, 4.0, 3.0, 2.5, 2.0, 1.5, 1.2, 1.0, 0.8):
        qp, fs, bs, frac = record_qps(bound)
        if frac >= 0.25:
            break
    count, nz = fs.shape
    a_mat = np.ascontiguousarray(qp.At.T)
    h = np.linalg.inv(qp.Hinv)  # the MPC's Hessian, from its factorization
    h = 0.5 * (h + h.T)
    cold, warm = setup_qp(h, a_mat), setup_qp(h, a_mat, warm_start=True)
    out = {name: (np.zeros((count, nz)), np.zeros((count, a_mat.shape[0])),
                  np.zeros(count, dtype=np.int64)) for name in ("cold", "warm")}
    solvers = {"cold": cold, "warm": warm}

    ticks = np.zeros(count, dtype=np.int64)
    hz = cycles_per_second()

    def ours(name: str) -> float:
        s = solvers[name]
        s.info[:] = 0  # each pass starts without a previous working set
        solve_sequence(s, fs, bs, *out[name], ticks)
        return per_qp(ticks / hz)

    peers: dict[str, object] = {}
    try:
        import daqp
    except ImportError:
        print("  DAQP unavailable (pip install quadilc[bench]); skipped")
    else:
        model = daqp.Model()
        model.setup(h, fs[0].copy(), a_mat, bs[0].copy())
        model.settings = {"primal_tol": 1e-10, "dual_tol": 1e-12}
        zd, ld = np.zeros((count, nz)), np.zeros((count, a_mat.shape[0]))
        wall = [0.0]

        def daqp_c() -> float:
            own = np.empty(count)
            t0 = time.perf_counter()
            for i in range(count):
                model.update(f=fs[i], bupper=bs[i])
                x, _, _, info = model.solve()
                zd[i], ld[i] = x, info["lam"]
                own[i] = info["solve_time"]
            wall[0] = time.perf_counter() - t0
            return per_qp(own)

        peers["daqp"] = (daqp_c, wall, zd, ld)
    try:
        import osqp
        from scipy import sparse
    except ImportError:
        print("  OSQP unavailable (pip install quadilc[bench]); skipped")
    else:
        prob = osqp.OSQP()
        prob.setup(sparse.triu(sparse.csc_matrix(h), format="csc"), fs[0].copy(),
                   sparse.csc_matrix(a_mat), np.full(a_mat.shape[0], -np.inf), bs[0].copy(),
                   warm_starting=True, eps_abs=1e-9, eps_rel=1e-9, polishing=True,
                   verbose=False)
        zo = np.zeros((count, nz))

        def osqp_c() -> float:
            own = np.empty(count)
            with quiet_stdout():
                for i in range(count):
                    prob.update(q=fs[i], u=bs[i])
                    res = prob.solve()
                    zo[i] = res.x
                    own[i] = res.info.solve_time
            return per_qp(own)

        peers["osqp"] = (osqp_c, [0.0], zo, None)

    runs: dict[str, list[float]] = {"cold": [], "warm": [], **{p: [] for p in peers}}
    wall_runs: list[float] = []
    ours("cold"), ours("warm")  # compile or load, warm the caches
    for fn, *_ in peers.values():
        fn()  # type: ignore[operator]
    for _ in range(repeats):
        runs["cold"].append(ours("cold"))
        runs["warm"].append(ours("warm"))
        for name, (fn, wall, *_) in peers.items():  # type: ignore[misc]
            runs[name].append(fn())
            if name == "daqp":
                wall_runs.append(wall[0])
    t = {name: Timing(name, tuple(rs)) for name, rs in runs.items()}
    zc, lc, sc_ = out["cold"]
    zw, lw, sw = out["warm"]
    res = {"qps": count, "variables": nz, "rows": int(a_mat.shape[0]), "input_bound": bound,
           "active_fraction": frac, "active_fraction_unbounded": natural,
           "solved_cold": int(np.sum(sc_ == QP_SOLVED)),
           "solved_warm": int(np.sum(sw == QP_SOLVED)),
           "kkt_cold": kkt(h, a_mat, fs, bs, zc, lc), "kkt_warm": kkt(h, a_mat, fs, bs, zw, lw),
           "warm_vs_cold_max_diff": float(np.max(np.abs(zw - zc))),
           "cold_us": t["cold"].summary(1e6), "warm_us": t["warm"].summary(1e6)}
    print(f"== mpc: {count} position-MPC QPs (n={nz}, m={a_mat.shape[0]}), axis by axis along "
          f"a 20 s lemniscate flight, |input| <= {bound} m/s^2 ==")
    print(f"  bounds active on {100 * frac:.1f} % (no input bounds: {100 * natural:.1f} %); "
          f"solved cold {res['solved_cold']}, warm {res['solved_warm']} of {count}")
    print(f"  quadilc solve_qp_kernel, cold start   {t['cold'].text(1e6, 'us', 3)}  KKT "
          f"{res['kkt_cold']:.1e}")
    print(f"  quadilc solve_qp_kernel, warm start   {t['warm'].text(1e6, 'us', 3)}  KKT "
          f"{res['kkt_warm']:.1e}; max |z_warm - z_cold| {res['warm_vs_cold_max_diff']:.1e}")
    if "daqp" in peers:
        _, _, zd, ld = peers["daqp"]  # type: ignore[misc]
        best = "warm" if t["warm"].median <= t["cold"].median else "cold"
        r = ratio(t["daqp"], t[best])
        w = Timing("daqp_wall", tuple(x / count for x in wall_runs))
        res.update(daqp_c_us=t["daqp"].summary(1e6), daqp_wall_us=w.summary(1e6),
                   daqp_over_quadilc=r.summary(), quadilc_variant=best,
                   kkt_daqp=kkt(h, a_mat, fs, bs, zd, ld),
                   max_diff_vs_daqp=float(np.max(np.abs(zc - zd))))
        print(f"  DAQP's own C solve_time               {t['daqp'].text(1e6, 'us', 3)}  -> "
              f"DAQP / quadilc ({best}) {r.text()}; max |z - z_DAQP| "
              f"{res['max_diff_vs_daqp']:.1e}")
        print(f"    (DAQP through its Python wrapper: {w.text(1e6, 'us', 3)} per QP)")
    if "osqp" in peers:
        _, _, zo, _ = peers["osqp"]  # type: ignore[misc]
        r = ratio(t["osqp"], t["cold"])
        res.update(osqp_c_us=t["osqp"].summary(1e6), osqp_over_quadilc=r.summary(),
                   osqp_max_diff=float(np.max(np.abs(zo - zc))))
        print(f"  OSQP's own solve_time (eps 1e-9)      {t['osqp'].text(1e6, 'us', 3)}  -> "
              f"{r.text()} of quadilc cold; max |z - z_quadilc| {res['osqp_max_diff']:.1e}")
    write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
