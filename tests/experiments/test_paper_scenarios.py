"""The paper's own scenario and the harder variants of the feasible one (issue 14).

Thresholds are the issue's targets (the paper's MPC-ILC row, 5 mm, 1 mm / 0.5 mm), not
measured figures; a target not met yet is a strict xfail that states what was measured.
"""

from pathlib import Path

import numpy as np
import pytest

from quadilc.experiments.config import load_config
from quadilc.sim.runner import run_trial

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
#: The paper's table, MPC-ILC row at trial 5: RMSE x, y, z in m.
PAPER_MPC_ILC = np.array([0.05, 0.04, 0.02])


def _fly(config: str, controller: str, trials: int) -> list:
    cfg = load_config(CONFIGS / config)
    ctl = cfg.controller(controller)
    return [run_trial(cfg.scenario, ctl, trial=j) for j in range(trials)]


def test_mpc_feedback_flies_the_literal_scenario_to_the_end():
    (trial,) = _fly("paper-literal.toml", "mpc", 1)
    assert trial.status.ok, trial.status
    # the tilt guard holds the body axis short of the Z-Y-X singularity
    assert np.abs(trial.states[:, 3:5]).max() < 0.5 * np.pi


@pytest.mark.parametrize("controller", ["mpc-ilc", "mpc-ilc-moments"])
def test_mpc_ilc_reaches_the_papers_row_on_the_papers_literal_scenario(controller):
    trials = _fly("paper-literal.toml", controller, 5)
    assert all(t.status.ok for t in trials), [str(t.status) for t in trials]
    rmse = np.array([t.rmse() for t in trials])
    assert np.all(rmse[4] <= PAPER_MPC_ILC), rmse[4]
    # never worse than the previous completed trial, on any axis
    assert np.all(np.diff(rmse, axis=0) <= 0.0), rmse


@pytest.mark.xfail(strict=True, reason="issue 14 item 3 not met. mpc-ilc rolls back and "
                   "stalls: 3-D 172, 686, 172, 189, 180 mm, trial 5 173 / 14 / 49 mm; "
                   "mpc-ilc-moments: 3-D 64, 79, 64, 53, 48 mm, trial 5 42 / 13 / 19 mm")
@pytest.mark.parametrize("controller", ["mpc-ilc", "mpc-ilc-moments"])
def test_mpc_ilc_converges_at_the_full_feasible_torque_disturbance(controller):
    trials = _fly("paper-full-torque.toml", controller, 5)
    rmse = np.array([t.rmse() for t in trials])
    r3 = np.sqrt(np.sum(rmse ** 2, axis=1))
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert np.all(rmse[4] <= 0.005), rmse[4]


@pytest.mark.xfail(strict=True, reason="issue 14 item 4 not met: paper preset mpc-ilc "
                   "1.9 / 2.3 / 1.4 mm at trial 5 and 1.37 / 1.78 / 0.94 mm at trial 10; "
                   "mpc-ilc-moments 1.43 / 1.86 / 1.43 and 1.07 / 1.35 / 0.69 mm")
@pytest.mark.parametrize("controller", ["mpc-ilc", "mpc-ilc-moments"])
def test_mpc_ilc_reaches_1_mm_on_the_paper_preset(controller):
    trials = _fly("paper.toml", controller, 10)
    rmse = np.array([t.rmse() for t in trials])
    assert np.all(rmse[4] <= 0.001), rmse[4]
    assert np.all(rmse[9] <= 0.0005), rmse[9]


def test_moment_learning_converges_monotonically_on_the_paper_preset():
    # learning the moments only where the attitude loop is authority-limited keeps the
    # updates monotone (2 % tolerance) over ten trials
    trials = _fly("paper.toml", "mpc-ilc-moments", 10)
    r3 = np.array([t.rmse_3d() for t in trials])
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
