"""The clock-offset alignment (learning/clock.py) on ``trial-variation`` without the drift:
``mpc-ilc`` learns for ``--learn`` trials with the alignment on, then its feedforward is
flown frozen on ``--flights`` fresh draws (trials 50, 51, ...), aligned and read by the
trial's index. ``--scatter 0`` removes the initial-state scatter. Takes about a minute:
``python benchmarks/clock_alignment.py``.
"""

from __future__ import annotations

import argparse
import copy
from dataclasses import replace
from pathlib import Path

import numpy as np

from quadilc.experiments.config import load_config
from quadilc.learning.clock import ClockSettings
from quadilc.learning.controller import SafetySettings
from quadilc.learning.laws import LawUpdate
from quadilc.sim.runner import run_trial

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "trial-variation.toml"


class _Frozen:
    name = "frozen"

    def update(self, ff, record, step):  # type: ignore[no-untyped-def]
        return LawUpdate(ff.copy(), step.memory)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--learn", type=int, default=10)
    ap.add_argument("--flights", type=int, default=6)
    ap.add_argument("--scatter", type=float, default=1.0, help="factor on the initial scatter")
    args = ap.parse_args()
    cfg = load_config(CONFIG)
    var = cfg.scenario.variation
    assert var is not None
    sc = replace(cfg.scenario, variation=replace(
        var, thrust_drift=0.0, initial_scatter=tuple(args.scatter * np.array(var.initial_scatter))))
    ctl = cfg.controller("mpc-ilc")
    ctl.clock = ClockSettings()  # type: ignore[union-attr]
    for j in range(args.learn):
        print(f"learning trial {j + 1}: {run_trial(sc, ctl, trial=j).rmse_3d() * 1e3:.2f} mm")
    ff = ctl.feedforward.copy()  # type: ignore[union-attr]
    for aligned in (True, False):
        got = []
        for j in range(50, 50 + args.flights):
            flown = copy.deepcopy(ctl)
            flown.law, flown.safety = _Frozen(), SafetySettings(enabled=False)  # type: ignore[union-attr]
            flown.identification = None  # type: ignore[union-attr]
            if not aligned:
                flown.clock, flown._offsets = None, []  # type: ignore[union-attr]
            flown.feedforward = ff.copy()  # type: ignore[union-attr]
            got.append(run_trial(sc, flown, trial=j).rmse_3d() * 1e3)
        a = np.array(got)
        print(f"{'aligned' if aligned else 'by index'}: {np.round(a, 2).tolist()} mm, "
              f"mean {a.mean():.2f}, sigma {100 * a.std() / a.mean():.0f} %")


if __name__ == "__main__":
    main()
