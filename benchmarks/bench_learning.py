"""One learning update against the simulation of a flight of the same length, same run.

For each trial length N (control periods of 10 ms; 2,000 = 20 s, 200,000 = 2,000 s), the
``mpc-ilc`` controller's first trial is flown on the paper lemniscate with the paper's
disturbance and its record kept; then, interleaved:

* the update ``mpc-ilc`` makes after that trial: its norm-optimal law's ``update`` (the
  closed loop linearized along the record, then the Riccati sweep), timed whole, with the
  linearization and the Riccati sweep alone beside it;
* the peer: ``run_trial`` of the ``mpc`` feedback over the same N periods (a flight).

Then the update as a user meets it: a fresh ``mpc-ilc`` flies one trial more than the
repeats, and each later trial's time less the median flight is the whole between-trials
work (identification, the law's update and the rehearsal of its step,
``docs/learning.md``); it shrinks once a converged learner skips steps not worth flying.
The rehearsal's linearizations and rehearsed flights per update are printed beside it.

The target is an update costing no more than two flights. ``python
benchmarks/bench_learning.py [--lengths 2000 200000] [--repeats N] [--json PATH]``; lengths of
100,000 and more are repeated a third as often (each update then takes minutes).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import Timing, machine, parser, positive_repeats, ratio, write_json

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning import rehearsal
from quadilc.learning.controller import LearningController
from quadilc.learning.laws import LawUpdate, LearningStep, NormOptimalLaw, TrialRecord
from quadilc.learning.lifted import norm_optimal_step
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

PAPER_GAINS = (0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011)


class Keep:
    """A learning law that learns nothing and keeps the record it was given."""

    name = "keep"
    record: TrialRecord | None = None

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        self.record = record
        return LawUpdate(ff, step.memory)


def one_length(n: int, repeats: int) -> dict[str, object]:
    params, ref = QuadrotorParams.paper(), Lemniscate()
    grid = TimeGrid(duration=n * 0.01, control_period=0.01, plant_substeps=10)
    scenario = Scenario(params, ref, PaperDisturbance(gains=PAPER_GAINS), grid)
    learner = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    assert isinstance(learner, LearningController)
    keep = Keep()
    learner.law = keep
    if not run_trial(scenario, learner).status.ok or keep.record is None:
        raise SystemExit(f"bench_learning: the {n}-sample trial did not complete")
    rec = keep.record
    law = NormOptimalLaw()
    feedback = make_controller("mpc", ref, params, grid.control_period, grid.duration)
    step = LearningStep.first(learner.linearize)
    t: dict[str, list[float]] = {"update": [], "linearize": [], "riccati": [], "flight": [],
                              "as_flown": []}
    law.update(rec.feedforward, rec, step)  # compile or load the kernels
    model = learner.linearize(rec)
    run_trial(scenario, feedback)
    for _ in range(repeats):
        t0 = time.perf_counter()
        law.update(rec.feedforward, rec, step)
        t["update"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        learner.linearize(rec)
        t["linearize"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        norm_optimal_step(model, rec.error, law.regularization, law.smoothness)
        t["riccati"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_trial(scenario, feedback)
        t["flight"].append(time.perf_counter() - t0)
    flight = float(np.median(t["flight"]))
    whole = make_controller("mpc-ilc", ref, params, grid.control_period, grid.duration)
    run_trial(scenario, whole)
    searched: list[rehearsal.GaussNewton] = []
    search = rehearsal.gauss_newton

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        searched.append(search(*args, **kwargs))
        return searched[-1]

    rehearsal.gauss_newton = counted  # type: ignore[assignment]
    try:
        for j in range(1, repeats + 1):
            t0 = time.perf_counter()
            run_trial(scenario, whole, trial=j)
            t["as_flown"].append(time.perf_counter() - t0 - flight)
    finally:
        rehearsal.gauss_newton = search  # type: ignore[assignment]
    lins = [g.linearizations for g in searched]
    flights = [g.flights for g in searched]
    tt = {k: Timing(k, tuple(v)) for k, v in t.items()}
    r = ratio(tt["update"], tt["flight"])
    r_flown = ratio(tt["as_flown"], tt["flight"])
    print(f"  {n:>8d}  update {tt['update'].text(1, 's', 3):>26}  (linearize "
          f"{tt['linearize'].text(1, 's', 3)}, Riccati {tt['riccati'].text(1, 's', 3)})  "
          f"flight {tt['flight'].text(1, 's', 3)}  -> update / flight {r.text()}  "
          f"(target <= 2)")
    print(f"  {n:>8d}  as flown {tt['as_flown'].text(1, 's', 3):>24}  (identification, update, "
          f"rehearsal)  -> / flight {r_flown.text()}; rehearsal per update: linearizations "
          f"{lins}, rehearsed flights {flights}")
    return {"samples": n, "update_s": tt["update"].summary(),
            "as_flown_s": tt["as_flown"].summary(), "as_flown_over_flight": r_flown.summary(),
            "rehearsal_linearizations": lins, "rehearsal_flights": flights,
            "linearize_s": tt["linearize"].summary(), "riccati_s": tt["riccati"].summary(),
            "flight_s": tt["flight"].summary(), "update_over_flight": r.summary()}


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__.splitlines()[0], 3)
    p.add_argument("--lengths", type=int, nargs="+", default=[2_000, 200_000],
                   help="trial lengths in samples (default 2000 200000)")
    args = p.parse_args(argv)
    repeats = positive_repeats(args.repeats)
    if any(n < 10 for n in args.lengths):
        raise SystemExit("--lengths: each must be at least 10 samples")
    print(f"({machine()})")
    print("== learning: one mpc-ilc update (linearize + Riccati) vs one 'mpc' flight of the "
          "same length ==")
    rows = [one_length(n, repeats if n < 100_000 else max(1, repeats // 3))
            for n in args.lengths]
    write_json(args.json, {"rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
