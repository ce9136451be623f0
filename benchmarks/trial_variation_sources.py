"""Where ``trial-variation``'s rises come from: ``mpc-ilc``'s 20 learning trials flown with
each source of trial-to-trial variation switched off in turn (initial scatter, clock
offsets, thrust drift), and the drift alone with and without the safety monitor (not a
speed benchmark). Takes about 75 s: ``python benchmarks/trial_variation_sources.py``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from quadilc.experiments.config import load_config
from quadilc.experiments.runner import run_experiment
from quadilc.sim.sensing import TrialVariation

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "trial-variation.toml"

#: case name -> (sources switched off, safety monitor on)
CASES = {
    "as configured": ((), True),
    "no initial scatter": (("scatter",), True),
    "no clock offsets": (("offsets",), True),
    "no drift": (("drift",), True),
    "drift alone": (("scatter", "offsets"), True),
    "drift alone, monitor off": (("scatter", "offsets"), False),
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args()
    cfg = load_config(CONFIG)
    assert cfg.scenario.variation is not None
    for case, (sources, monitor) in CASES.items():
        var = without(cfg.scenario.variation, sources)
        flown = replace(cfg, scenario=replace(cfg.scenario, variation=var),
                        controllers=("mpc-ilc",), trials=args.trials)
        rolled: list[int] = []

        def setup(name, ctl, monitor=monitor):  # type: ignore[no-untyped-def]
            ctl.safety = replace(ctl.safety, enabled=monitor)

        def finish(name, ctl, rolled=rolled):  # type: ignore[no-untyped-def]
            rolled.extend(e.trial + 1 for e in ctl.events if e.rolled_back)

        run = run_experiment(flown, setup=setup, finish=finish).runs["mpc-ilc"]
        mm = np.array([1e3 * t.rmse_3d() for t in run.trials])
        rises = int(np.sum(mm[1:] > 1.02 * mm[:-1]))
        print(f"{case}: {np.round(mm, 1).tolist()} mm; {rises} of {mm.size - 1} steps rise "
              f"above 2 %; rolled back after trials {rolled or 'none'}")


if __name__ == "__main__":
    main()
