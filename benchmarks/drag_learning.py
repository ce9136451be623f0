"""mpc-ilc under unmodelled rotor drag on the rigid-body plant (docs/learning.md).

The paper vehicle on the rigid-body plant (rotor drag scaled by ``drag_scale``, no motor
lag, the paper disturbance scaled as in ``configs/rigid-body.toml``), lemniscate, 20 s,
10 trials; the vehicle's mass varies, the controllers' model is always 0.8 kg without drag.
Prints the 3-D RMSE per trial (mm) and the trials rolled back.

    PYTHONPATH=src python benchmarks/drag_learning.py [--cases 0.8:1 0.8:2 0.64:1 ...]
"""

from __future__ import annotations

import argparse

from quadilc.experiments.config import ExperimentConfig, parse_config, read_toml
from quadilc.sim.runner import run_trial

CASES = ("0.8:1", "0.8:2", "0.64:1", "0.96:1", "0.64:2", "0.96:2", "0.8:0")


def config(mass: float, drag_scale: float) -> ExperimentConfig:
    """``configs/rigid-body.toml`` with a vehicle of ``mass`` kg (rotor ceiling of the
    0.8 kg model), ``drag_scale`` × its aerodynamics, no motor lag; model 0.8 kg."""
    raw = read_toml("configs/rigid-body.toml")
    raw["vehicle"] = {**raw["vehicle"], "motor_time_constant": 0.0, "mass": mass,
                      "thrust_to_weight": 2.5 * 0.8 / mass, "drag_scale": drag_scale}
    raw["model"] = {"mass_scale": 0.8 / mass}
    raw["experiment"] = {**raw["experiment"], "controllers": ["mpc-ilc"]}
    return parse_config(raw, "drag")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), help="MASS:DRAG_SCALE")
    ap.add_argument("--controller", default="mpc-ilc")
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    for case in args.cases:
        mass, drag = (float(v) for v in case.split(":"))
        cfg = config(mass, drag)
        ctl = cfg.controller(args.controller)
        out = [run_trial(cfg.scenario, ctl, trial=j).rmse_3d() * 1e3
               for j in range(args.trials)]
        back = [e.trial + 1 for e in ctl.events if e.rolled_back]
        print(f"mass {mass} kg, drag x{drag}: " + " ".join(f"{v:.1f}" for v in out)
              + f"  rollbacks at {back}", flush=True)


if __name__ == "__main__":
    main()
