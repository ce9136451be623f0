"""Pin the figures of every shipped scenario, so a redesign can prove it changed no result.

``python tests/pins/pin_configs.py`` flies every config in ``configs/`` (not sweeps) and
writes ``tests/pins/pins.json``: per machine kind (:func:`machine`), per config, controller
and trial (the first ``TRIALS``), a SHA-256 of the logged states and inputs and the RMSE per
axis. ``tests/test_pins.py`` flies the same trials again and compares bit for bit on a
machine kind pinned. A deliberate behaviour change re-pins in its own commit, and the
pins of every other machine kind are then dropped (they no longer hold, and only that
machine can take them again); ``--add`` adds this machine kind's pins to the others, for a
commit that changed no behaviour (the test on a pinned machine kind proves it).
"""

from __future__ import annotations

import hashlib
import json
import platform
import re
import sys
from pathlib import Path

import numpy as np

from quadilc.experiments.config import load_config
from quadilc.sim.runner import run_trial

CONFIGS = Path(__file__).resolve().parents[2] / "src" / "quadilc" / "configs"
TRIALS = 3  # the first trials of each config: feedback and two learning updates
PINS = Path(__file__).resolve().parent / "pins.json"


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def fly(config: Path, trials: int | None = None) -> dict[str, list[dict[str, object]]]:
    """Per controller, per trial: digest of states and inputs, RMSE (x, y, z), status."""
    cfg = load_config(config)
    sc = cfg.scenario
    out: dict[str, list[dict[str, object]]] = {}
    for name in cfg.controllers:
        ctl = cfg.controller(name)  # as `quadilc run` builds it: output, drag and clock too
        rows = []
        for j in range(cfg.trials if trials is None else min(trials, cfg.trials)):
            r = run_trial(sc, ctl, trial=j)
            rows.append({"digest": digest(r.states, r.inputs),
                         "rmse": [float(v) for v in r.rmse()],
                         "status": r.status.kind.value})
        out[name] = rows
    return out


def machine() -> str:
    """What digests depend on beyond the code: CPU flags (OpenBLAS picks kernels by them)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
        flags = re.search(r"^flags\s*:(.*)$", info, re.M)
        cpu = hashlib.sha256((flags.group(1) if flags else "").encode()).hexdigest()[:16]
    except OSError:
        cpu = "unknown"
    return f"{platform.machine()}-{cpu}-numpy{np.__version__}"


def shipped() -> list[Path]:
    """Every shipped scenario (not sweeps), but RotorPy's (slow; tested on its own)."""
    return sorted(p for p in CONFIGS.glob("*.toml")
                  if "base" not in p.read_text() and '"rotorpy"' not in p.read_text())


def load() -> dict[str, dict[str, object]]:
    """The pins: machine kind → config → controller → per-trial rows."""
    return dict(json.loads(PINS.read_text())) if PINS.exists() else {}


def main(argv: list[str]) -> int:
    add = argv == ["--add"]
    if argv and not add:
        print("usage: python tests/pins/pin_configs.py [--add]", file=sys.stderr)
        return 2
    pins = load() if add else {}
    here = machine()
    pins[here] = {p.stem: fly(p, TRIALS) for p in shipped()}
    tmp = PINS.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(pins, indent=1) + "\n")
    tmp.replace(PINS)
    print(f"pinned {len(pins[here])} configs for {here} in {PINS} "
          f"({len(pins)} machine kinds)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
