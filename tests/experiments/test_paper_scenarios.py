"""The paper's own scenario and the harder variants of the feasible one (issue 14).

Thresholds are the issue's targets (the paper's MPC-ILC row, 5 mm, 1 mm / 0.5 mm), not
measured figures; a target not met yet is a strict xfail that states what was measured.
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadilc.control.base import ControlDiagnostics
from quadilc.disturbances import Constant
from quadilc.experiments.config import load_config
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, initial_state, run_trial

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


@pytest.mark.parametrize("controller", [
    # mpc-ilc's attitude loop has the rotors' authority at the thrust commanded, so a learned
    # acceleration can turn the vehicle; mpc-ilc-moments also learns the moments;
    # mpc-ilc-fixed's saturated attitude loop is where the lifted model mispredicts every
    # undamped step, and its damped steps learn (docs/learning.md, "Damped steps")
    "mpc-ilc", "mpc-ilc-moments", "mpc-ilc-fixed"])
def test_mpc_ilc_converges_at_the_full_feasible_torque_disturbance(controller):
    trials = _fly("paper-full-torque.toml", controller, 5)
    rmse = np.array([t.rmse() for t in trials])
    r3 = np.sqrt(np.sum(rmse ** 2, axis=1))
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert np.all(rmse[4] <= 0.005), rmse[4]


@pytest.mark.parametrize("controller", ["mpc-ilc", "mpc-ilc-moments"])
def test_mpc_ilc_reaches_1_mm_on_the_paper_preset(controller):
    trials = _fly("paper.toml", controller, 10)
    rmse = np.array([t.rmse() for t in trials])
    assert np.all(rmse[4] <= 0.001), rmse[4]
    assert np.all(rmse[9] <= 0.0005), rmse[9]


@pytest.mark.parametrize("config", ["circle.toml", "figure8.toml"])
def test_mpc_ilc_reaches_the_same_order_on_other_references(config):
    # the settings that reach 1 mm on the lemniscate are not tuned to it: the same order
    # (1 mm per axis at trial 5) on the circle and the figure-8, falling every trial
    trials = _fly(config, "mpc-ilc", 5)
    rmse = np.array([t.rmse() for t in trials])
    r3 = np.sqrt(np.sum(rmse ** 2, axis=1))
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert np.all(rmse[4] <= 0.001), rmse[4]


def test_smc_ilc_and_robust_ilc_fly_the_papers_literal_scenario_to_the_end():
    # their own budget (disturbance estimates, loops scaled to the actuators); their figures
    # are reported beside the paper's (docs/paper-scenario.md), no target on them
    for controller in ("smc-ilc", "robust-ilc"):
        trials = _fly("paper-literal.toml", controller, 2)
        assert all(t.status.ok for t in trials), (controller, [str(t.status) for t in trials])


def test_the_trim_start_holds_the_flight_the_disturbance_at_t0_asks_for():
    # a constant force on a hover: started in its trim, the thrust that cancels it keeps the
    # vehicle on the point; started on the undisturbed reference (level) it drifts at once
    force = np.array([0.4, -0.3, 0.2])
    sc = Scenario(params=QuadrotorParams.paper(), reference=Hover(point=(0, 0, 1)),
                  disturbance=Constant(np.r_[force, 0.0, 0.0, 0.0]),
                  grid=TimeGrid(0.5, 0.01, 10), initial="trim")
    x0 = initial_state(sc.params, sc.reference, "trim", force=np.tile(force, (3, 1)))
    thrust = float(np.linalg.norm(force + sc.params.weight * np.array([0.0, 0.0, 1.0])))
    hold = _Hold(thrust)
    trim = run_trial(sc, hold)
    level = run_trial(replace(sc, initial="reference"), hold)
    assert np.abs(x0[3:5]).min() > 0.02  # it does tilt against the force
    assert np.abs(trim.position_error).max() < 1e-6
    assert np.abs(level.position_error).max() > 1e-2


def test_the_trim_start_needs_the_force():
    with pytest.raises(ValueError, match="force"):
        initial_state(QuadrotorParams.paper(), Hover(), "trim")


class _Hold:
    """Holds a thrust with zero moments (an open-loop controller)."""

    name = "hold"
    control_period = 0.01

    def __init__(self, thrust):
        self.thrust = thrust

    def begin_trial(self):
        pass

    def compute(self, t, state):
        return np.array([self.thrust, 0.0, 0.0, 0.0])

    def end_trial(self):
        pass

    @property
    def diagnostics(self):
        return ControlDiagnostics()


def test_moment_learning_converges_monotonically_on_the_paper_preset():
    # learning the moments only where the attitude loop is authority-limited keeps the
    # updates monotone (2 % tolerance) over ten trials
    trials = _fly("paper.toml", "mpc-ilc-moments", 10)
    r3 = np.array([t.rmse_3d() for t in trials])
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
