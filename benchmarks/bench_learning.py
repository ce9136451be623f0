"""One learning update against the simulation of a flight of the same length, same run.

For each trial length N (control periods of 10 ms; 2,000 = 20 s, 200,000 = 2,000 s), the
``mpc-ilc`` controller's first trial is flown on the paper lemniscate with the paper's
disturbance and its record kept, and flown again with the same feedforward (a converged
repeat: the trajectory did not move); then, interleaved:

* the first update ``mpc-ilc`` makes after that trial: its norm-optimal law's ``update``
  (the vehicle identified, the closed loop linearized along the record, the Riccati
  factorization and sweeps), timed whole, with nothing kept from before, and the
  linearization and the Riccati factorization alone beside it;
* the update of the converged repeat, with the first update's memory: the linearization
  kept is checked against the repeat (one forward sweep of the lifted model) and reused
  with its factorization, so it is the identification, that check and the sweeps
  (``docs/architecture.md``, "Reuse between trials");
* the peer: ``run_trial`` of the ``mpc`` feedback over the same N periods (a flight).

Then the update as a user meets it: a fresh ``mpc-ilc`` flies trial after trial (at most
``--trials``), and each trial's time less the median flight is the whole between-trials
work (identification, the law's update and the rehearsal of its step,
``docs/learning.md``). It is printed for the learning trials (the feedforward moved) and for
the converged ones (flown with the feedforward of the trial before, where every
linearization is reused), with the linearizations taken afresh, the rehearsal's
linearizations (fresh or kept) and the rehearsals it flew (not returned kept).

The target is an update costing no more than two flights. ``python
benchmarks/bench_learning.py [--lengths 2000 200000] [--repeats N] [--trials N] [--json
PATH]``; lengths of 100,000 and more are repeated a third as often (each update then takes
seconds) and fly at most half the trials.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import (
    Timing,
    machine,
    paper_disturbance,
    parser,
    ratio,
    write_json,
)

from quadilc.experiments.registry import make_controller
from quadilc.learning import lifted, rehearsal
from quadilc.learning.controller import LearningController
from quadilc.learning.laws import LawUpdate, LearningStep, NormOptimalLaw, TrialRecord
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial


class Keep:
    """A learning law that learns nothing and keeps the record it was given."""

    name = "keep"
    record: TrialRecord | None = None

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        self.record = record
        return LawUpdate(ff, step.memory)


def one_length(n: int, repeats: int, trials: int) -> dict[str, object]:
    params, ref = QuadrotorParams.paper(), Lemniscate()
    grid = TimeGrid(duration=n * 0.01, control_period=0.01, plant_substeps=10)
    scenario = Scenario(params, ref, paper_disturbance(), grid)
    learner = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    assert isinstance(learner, LearningController)
    keep = Keep()
    learner.law = keep
    recs = []
    for j in range(2):  # the trial, then its converged repeat (Keep keeps the feedforward)
        if not run_trial(scenario, learner, trial=j).status.ok or keep.record is None:
            raise SystemExit(f"bench_learning: the {n}-sample trial did not complete")
        recs.append(keep.record)
    rec, again = recs
    law = NormOptimalLaw()
    feedback = make_controller("mpc", ref, params, grid.control_period, grid.duration)
    step = LearningStep.first(learner.linearize)
    t: dict[str, list[float]] = {"update": [], "converged": [], "linearize": [], "riccati": [],
                              "flight": []}
    law.update(rec.feedforward, rec, step)  # compile or load the kernels
    run_trial(scenario, feedback)
    reused = []
    for _ in range(repeats):
        lifted.forget(learner.feedback)  # the first update: nothing kept
        t0 = time.perf_counter()
        first = law.update(rec.feedforward, rec, step)
        t["update"].append(time.perf_counter() - t0)
        later = LearningStep(1, 1.0, rec, first.memory, learner.linearize)
        t0 = time.perf_counter()
        conv = law.update(again.feedforward, again, later)
        t["converged"].append(time.perf_counter() - t0)
        reused.append(conv.memory.model is first.memory.model)
        lifted.forget(learner.feedback)
        t0 = time.perf_counter()
        model = learner.linearize(rec)
        t["linearize"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        lifted.NormOptimalSolver.factor(lifted.LTVModel(model.a, model.b), law.regularization,
                                        law.smoothness).step(rec.error)
        t["riccati"].append(time.perf_counter() - t0)
        del model, first, conv, later
        t0 = time.perf_counter()
        run_trial(scenario, feedback)
        t["flight"].append(time.perf_counter() - t0)
    lifted.forget(learner.feedback)
    flight = float(np.median(t["flight"]))
    flown = as_flown(scenario, ref, params, grid, trials, repeats, flight)
    tt = {k: Timing(k, tuple(v)) for k, v in t.items()}
    r = ratio(tt["update"], tt["flight"])
    r_conv = ratio(tt["converged"], tt["flight"])
    print(f"  {n:>8d}  first update {tt['update'].text(1, 's', 3):>24}  (linearize "
          f"{tt['linearize'].text(1, 's', 3)}, Riccati {tt['riccati'].text(1, 's', 3)})  "
          f"flight {tt['flight'].text(1, 's', 3)}  -> update / flight {r.text()}  "
          f"({'meets' if r.median <= 2 else 'misses'} the target <= 2)")
    print(f"  {n:>8d}  converged update {tt['converged'].text(1, 's', 3):>20}  (linearization "
          f"reused: {all(reused)})  -> update / flight {r_conv.text()}  "
          f"({'meets' if r_conv.median <= 2 else 'misses'} the target <= 2)")
    out: dict[str, object] = {
        "samples": n, "update_s": tt["update"].summary(),
        "converged_update_s": tt["converged"].summary(), "converged_reused": all(reused),
        "linearize_s": tt["linearize"].summary(), "riccati_s": tt["riccati"].summary(),
        "flight_s": tt["flight"].summary(), "update_over_flight": r.summary(),
        "converged_update_over_flight": r_conv.summary()}
    for kind, rows in flown.items():
        if not rows:
            print(f"  {n:>8d}  as flown, {kind}: none in {trials} trials")
            continue
        work = Timing(kind, tuple(w for w, _, _, _ in rows))
        over = work.median / flight
        print(f"  {n:>8d}  as flown, {kind} trials {work.text(1, 's', 3):>16}  (identification, "
              f"update, rehearsal)  -> / flight {over:.2f}x "
              f"({'meets' if over <= 2 else 'misses'} the target <= 2); fresh linearizations "
              f"{[f for _, f, _, _ in rows]}, rehearsal linearizations {[g for _, _, g, _ in rows]}"
              f", rehearsals flown {[h for _, _, _, h in rows]}")
        out[f"as_flown_{kind}_s"] = work.summary()
        out[f"as_flown_{kind}_over_flight"] = over
        out[f"as_flown_{kind}_counts"] = [list(r[1:]) for r in rows]
    return out


def as_flown(scenario: Scenario, ref: Lemniscate, params: QuadrotorParams, grid: TimeGrid,
             trials: int, repeats: int, flight: float
             ) -> dict[str, list[tuple[float, int, int, int]]]:
    """A fresh ``mpc-ilc`` flown trial after trial: per trial after the first, (its time
    less ``flight`` s, linearizations taken afresh, the rehearsal's linearizations, kept or
    not, and its rehearsals flown, not kept), as learning trials (the feedforward moved)
    and converged ones (it did not); stops after ``repeats`` converged trials or ``trials``
    trials."""
    whole = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    assert isinstance(whole, LearningController)
    run_trial(scenario, whole)
    searched: list[rehearsal.GaussNewton] = []
    search, fresh, flier = rehearsal.gauss_newton, lifted._linearized, rehearsal._fly
    taken = [0, 0]

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        searched.append(search(*args, **kwargs))
        return searched[-1]

    def linearized(*args, **kwargs):  # type: ignore[no-untyped-def]
        taken[0] += 1
        return fresh(*args, **kwargs)

    def flown(*args, **kwargs):  # type: ignore[no-untyped-def]
        taken[1] += 1
        return flier(*args, **kwargs)

    rows: dict[str, list[tuple[float, int, int, int]]] = {"learning": [], "converged": []}
    rehearsal.gauss_newton = counted  # type: ignore[assignment]
    lifted._linearized = linearized  # type: ignore[assignment]
    rehearsal._fly = flown  # type: ignore[assignment]
    try:
        for j in range(1, trials):
            flown_ff = whole.feedforward.copy()
            previous = whole.last_record
            searched.clear()
            taken[0] = taken[1] = 0
            t0 = time.perf_counter()
            run_trial(scenario, whole, trial=j)
            work = time.perf_counter() - t0 - flight
            same = previous is not None and np.array_equal(previous.feedforward, flown_ff)
            g = searched[-1] if searched else None
            rows["converged" if same else "learning"].append(
                (work, taken[0], g.linearizations if g else 0, taken[1]))
            if len(rows["converged"]) >= repeats:
                break
    finally:
        rehearsal.gauss_newton = search  # type: ignore[assignment]
        lifted._linearized = fresh  # type: ignore[assignment]
        rehearsal._fly = flier
    return rows


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0], 3)
    p.add_argument("--lengths", type=int, nargs="+", default=[2_000, 200_000],
                   help="trial lengths in samples (default 2000 200000)")
    p.add_argument("--trials", type=int, default=12,
                   help="trials mpc-ilc flies at most for the as-flown figures (default 12)")
    args = p.parse_args(argv)
    repeats = args.repeats
    if any(n < 10 for n in args.lengths):
        raise SystemExit("--lengths: each must be at least 10 samples")
    print(f"({machine()})")
    print("== learning: one mpc-ilc update (first, and in a converged trial reusing the "
          "linearization) vs one 'mpc' flight of the same length ==")
    if args.trials < 2:
        raise SystemExit("--trials: must be at least 2")
    rows = [one_length(n, repeats, args.trials) if n < 100_000
            else one_length(n, max(1, repeats // 3), max(2, args.trials // 2))
            for n in args.lengths]
    write_json(args.json, {"rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
