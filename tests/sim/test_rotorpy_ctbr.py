"""mpc-ilc through RotorPy's own rate loop (cmd_ctbr): issue 15 item 1 on RotorPy's plant."""

from pathlib import Path

import pytest

pytest.importorskip("rotorpy.vehicles.multirotor")

from quadilc.experiments.config import load_config  # noqa: E402
from quadilc.sim.runner import run_trial  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.slow
def test_mpc_ilc_learns_around_rotorpys_rate_loop():
    # the shipped scenario: 20 s lemniscate, RotorPy 3.0.0 with rotor drag, 30 ms rotor lag,
    # its rate loop (k_w = 12) and per-rotor clipping; a few minutes of wall time
    cfg = load_config(CONFIGS / "rotorpy-ctbr.toml")
    ctl = cfg.controller("mpc-ilc")
    rmse = [run_trial(cfg.scenario, ctl, j).rmse_3d() for j in range(5)]
    # issue 15 item 1: never worse than the previous trial (2 % tolerance) ...
    assert all(b <= 1.02 * a for a, b in zip(rmse, rmse[1:], strict=False)), rmse
    assert rmse[4] <= 0.010, rmse  # ... and <= 10 mm 3-D at trial 5
