"""Each of issue 8's learning features against its switched-off twin, in the same run.

Two references (lemniscate, circle) x two disturbance conditions each. Prints a Markdown
table (the README's). Takes a few minutes: ``python benchmarks/learning_features.py``.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np

from quadilc.experiments.config import parse_config
from quadilc.experiments.runner import run_experiment

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _load(name: str) -> dict:  # type: ignore[type-arg]
    return tomllib.loads((CONFIGS / name).read_text())


def _fly(raw: dict, controllers: list[str], trials: int):  # type: ignore[no-untyped-def, type-arg]
    raw = copy.deepcopy(raw)
    raw["experiment"] = {"trials": trials, "controllers": controllers}
    return run_experiment(parse_config(raw)).runs


def constrained(reference: str, scale: float) -> str:
    raw = _load("paper.toml")
    raw["reference"] = {"type": reference}
    raw["disturbance"] = {"type": "scaled", "factor": scale, "part": raw["disturbance"]}
    runs = _fly(raw, ["mpc-ilc-constrained", "mpc-ilc-clipped"], 5)
    c, k = (np.array([t.rmse_3d() for t in runs[n].trials])
            for n in ("mpc-ilc-constrained", "mpc-ilc-clipped"))
    act = runs["mpc-ilc-constrained"].trials[-1].diagnostics.constraint_activity
    return (f"| constraint-aware vs clipped | {reference}, D x{scale} | "
            f"{c[-1] * 1000:.1f} mm ({act:.0%} of limits active) | {k[-1] * 1000:.1f} mm |")


def kalman(reference: str, gust: float) -> str:
    raw = _load("realistic.toml")
    raw["reference"] = {"type": reference}
    raw["disturbance"]["parts"][1]["intensity"] = gust
    runs = _fly(raw, ["mpc-ilc-kf", "mpc-ilc"], 20)
    kf, plain = (np.array([t.rmse_3d() for t in runs[n].trials[10:]])
                 for n in ("mpc-ilc-kf", "mpc-ilc"))
    return (f"| Kalman-filtered vs raw error | {reference}, gust {gust} m/s + noise | "
            f"{kf.mean() * 1000:.1f} ± {kf.std() * 1000:.1f} mm | "
            f"{plain.mean() * 1000:.1f} ± {plain.std() * 1000:.1f} mm |")


def safe(reference: str, force: float) -> str:
    raw = _load("safe-learning.toml")
    raw["reference"] = {"type": reference}
    raw["faults"][0]["force"] = [force, 0.0, 0.0]
    s_run = _fly(raw, ["mpc-ilc"], 10)["mpc-ilc"]
    del raw["bounds"]
    p_run = _fly(raw, ["mpc-ilc"], 10)["mpc-ilc"]
    horizons = " → ".join(f"{t.times[-1]:.1f}" for t in s_run.trials[:6])
    return (f"| safe vs plain learning | {reference}, gust burst {force} N | "
            f"max {max(t.max_error() for t in s_run.trials) * 1000:.0f} mm, "
            f"horizon {horizons} s…, final {s_run.trials[-1].rmse_3d() * 1000:.1f} mm | "
            f"max {max(t.max_error() for t in p_run.trials) * 1000:.0f} mm, "
            f"final {p_run.trials[-1].rmse_3d() * 1000:.1f} mm |")


def main() -> None:
    print("| feature vs twin | scenario | with the feature | without (twin) |")
    print("|---|---|---|---|")
    for ref in ("lemniscate", "circle"):
        for scale in (1.0, 0.5):
            print(constrained(ref, scale), flush=True)
        for gust in (1.0, 2.0):
            print(kalman(ref, gust), flush=True)
        for force in (2.0, 1.0):
            print(safe(ref, force), flush=True)


if __name__ == "__main__":
    main()
