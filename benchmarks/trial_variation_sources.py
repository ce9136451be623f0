"""Where ``trial-variation``'s rises come from: ``mpc-ilc``'s 20 learning trials flown with
each source of trial-to-trial variation switched off in turn (initial scatter, clock
offsets, thrust drift), without the correction for the trial's start, and the drift alone
with and without the safety monitor (not a speed benchmark). Then the start's own floor:
for each trial's drawn initial deviation (from the draws' mean), the RMSE the lifted
model predicts is left after the best correction it knows (learning/start.py), with the
smoothness weight as the law has it and 10 and 100 times smaller; what no feedforward on
that model removes, trial by trial. Takes about 90 s:
``python benchmarks/trial_variation_sources.py``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from quadilc.experiments.config import load_config
from quadilc.experiments.runner import run_experiment
from quadilc.learning.controller import LearningController
from quadilc.learning.start import free_response, start_correction
from quadilc.sim.sensing import TrialVariation

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "trial-variation.toml"

#: case name -> (sources switched off, safety monitor on, the start corrected)
CASES = {
    "as configured": ((), True, True),
    "no start correction": ((), True, False),
    "no initial scatter": (("scatter",), True, True),
    "no clock offsets": (("offsets",), True, True),
    "no clock offsets, no start correction": (("offsets",), True, False),
    "no drift": (("drift",), True, True),
    "drift alone": (("scatter", "offsets"), True, True),
    "drift alone, monitor off": (("scatter", "offsets"), False, True),
}


def without(var: TrialVariation, sources: tuple[str, ...]) -> TrialVariation:
    """``var`` with the named sources of variation switched off."""
    if "scatter" in sources:
        var = replace(var, initial_scatter=0.0)
    if "offsets" in sources:
        var = replace(var, start_offset=0.0)
    if "drift" in sources:
        var = replace(var, thrust_drift=0.0)
    return var


def rises(mm: np.ndarray) -> int:
    """Steps of a sequence that rise by more than 2 %."""
    return int(np.sum(mm[1:] > 1.02 * mm[:-1]))


def start_floor(ctl: LearningController, var: TrialVariation, trials: int,
                smoothness: float) -> np.ndarray:
    """mm, per trial: the start's deviation from the draws' mean flown with the best
    correction ``ctl``'s last lifted model knows (its own regularization, ``smoothness``),
    as that model predicts it."""
    model = ctl._start_model
    assert model is not None
    draws = np.array([var.realize(j)[0] for j in range(trials)])
    out = []
    for drawn in draws - draws.mean(axis=0):
        deviation = np.zeros(model.a.shape[1])
        deviation[:12] = drawn
        left = free_response(model, deviation) + model.apply(start_correction(
            model, deviation, ctl.law.regularization, smoothness))  # type: ignore[attr-defined]
        out.append(1e3 * np.sqrt(np.mean(np.sum(left ** 2, axis=1))))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args()
    cfg = load_config(CONFIG)
    assert cfg.scenario.variation is not None
    learned: list[LearningController] = []
    for case, (sources, monitor, start) in CASES.items():
        var = without(cfg.scenario.variation, sources)
        flown = replace(cfg, scenario=replace(cfg.scenario, variation=var),
                        controllers=("mpc-ilc",), trials=args.trials)
        rolled: list[int] = []

        def setup(name, ctl, monitor=monitor, start=start):  # type: ignore[no-untyped-def]
            ctl.safety = replace(ctl.safety, enabled=monitor)
            if not start:
                ctl.start = None

        def finish(name, ctl, rolled=rolled):  # type: ignore[no-untyped-def]
            rolled.extend(e.trial + 1 for e in ctl.events if e.rolled_back)
            if not learned:  # the configured one: its model for the start's floor
                learned.append(ctl)

        run = run_experiment(flown, setup=setup, finish=finish, workers=1).runs["mpc-ilc"]
        mm = np.array([1e3 * t.rmse_3d() for t in run.trials])
        print(f"{case}: {np.round(mm, 1).tolist()} mm; {rises(mm)} of {mm.size - 1} steps rise "
              f"above 2 %; trials 10-{mm.size} average {mm[9:].mean():.2f} mm; rolled back "
              f"after trials {rolled or 'none'}")
    law = learned[0].law
    for scale in (1.0, 0.1, 0.01):
        floor = start_floor(learned[0], cfg.scenario.variation, args.trials,
                            law.smoothness * scale)  # type: ignore[attr-defined]
        print(f"the start's floor, smoothness x{scale:g}: {np.round(floor, 2).tolist()} mm; "
              f"{rises(floor)} of {floor.size - 1} steps rise above 2 %")


if __name__ == "__main__":
    main()
