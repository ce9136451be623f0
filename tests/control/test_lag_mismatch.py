"""An unmodelled motor lag costs the MPC cascade what it costs the nominal vehicle, also on
a vehicle whose mass and inertia the model gets wrong (rigid-body plant, paper disturbance).

The vehicle 20 % lighter than its model with 20 % more inertia asks the rotors for most of
their roll/pitch authority; the yaw, whose authority is a small fraction of it, is what the
allocation's priority gives up. Inverting the thrust direction at the reference's yaw then
turned the thrust away from the position loop's command by the yaw error (up to 0.9 rad
with a 30 ms lag), the estimates chased that rotation, and the flight went from 217 mm
without the lag to 914 mm with it (docs/paper-scenario.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from quadilc.experiments.config import read_toml
from quadilc.experiments.runner import run_experiment
from quadilc.experiments.sweep import Task, task_config

BASE = Path(__file__).resolve().parents[2] / "configs" / "rigid-body.toml"


def _rmse(mass_mismatch: float, inertia_mismatch: float, lag: float) -> float:
    task = Task(task_id="t", controller="mpc", seed=0, disturbance_scale=1.0,
                gust_intensity=0.0, mass_mismatch=mass_mismatch,
                inertia_mismatch=inertia_mismatch, motor_lag=lag, drag_scale=0.0, trials=1)
    trial = run_experiment(task_config(read_toml(BASE), task)).runs["mpc"].trials[0]
    assert trial.status.ok, trial.status
    return trial.rmse_3d()


@pytest.fixture(scope="module")
def nominal_lag_cost() -> float:
    # on the vehicle the model describes, the 30 ms lag costs 15 % (77 -> 88 mm)
    return _rmse(1.0, 1.0, 0.03) / _rmse(1.0, 1.0, 0.0)


def test_the_lag_costs_the_mismatched_vehicle_what_it_costs_the_nominal_one(nominal_lag_cost):
    # the same 20 s lemniscate; the lag may cost the mismatched vehicle at most 1.5 times
    # its relative cost on the nominal one, not the fourfold it cost before
    without = _rmse(1.25, 1.0 / 1.2, 0.0)
    with_lag = _rmse(1.25, 1.0 / 1.2, 0.03)
    assert with_lag <= 1.5 * nominal_lag_cost * without, (with_lag, without, nominal_lag_cost)
