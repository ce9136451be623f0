"""Logs replay exactly: each trial re-flown by the plant alone from its logged commands."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from quadilc.cli import main
from quadilc.experiments.config import parse_config
from quadilc.experiments.replay import replay
from quadilc.experiments.runner import run_experiment
from quadilc.report.store import load_results, write_results

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
FEATURES = ["paper", "paper-literal", "faults", "realistic", "vehicle", "trial-variation",
            "autopilot", "rigid-body", "safe-learning"]


def short(name, trials=2, duration=None, controllers=None):
    raw = tomllib.loads((CONFIGS / f"{name}.toml").read_text())
    raw = copy.deepcopy(raw)
    raw.setdefault("experiment", {})["trials"] = trials
    if controllers:
        raw["experiment"]["controllers"] = controllers
    if duration:
        raw.setdefault("grid", {})["duration"] = duration
    return parse_config(raw, name)


@pytest.mark.parametrize("name", FEATURES)
def test_every_kind_of_shipped_scenario_replays_exactly(tmp_path, name):
    cfg = short(name)
    result = run_experiment(cfg)
    write_results(result, tmp_path / "r", 0.0)
    rows = replay(load_results(tmp_path / "r"))
    assert len(rows) == 2 * len(cfg.controllers)
    assert max(r.position for r in rows) <= 1e-9, rows
    assert all(r.periods > 0 for r in rows)


def test_rotorpy_replays_exactly(tmp_path):
    pytest.importorskip("rotorpy")
    result = run_experiment(short("rotorpy", trials=1, duration=1.0, controllers=["mpc"]))
    (row,) = replay(result)
    assert row.position <= 1e-9


def test_a_replay_notices_a_log_that_was_not_what_the_plant_saw(tmp_path, capsys):
    result = run_experiment(short("paper", trials=1, duration=2.0, controllers=["mpc"]))
    t = result.runs["mpc"].trials[0]
    t.inputs[50, 0] += 0.5  # a command the plant never received
    (row,) = replay(result)
    assert row.position > 1e-6
    write_results(result, tmp_path / "r", 0.0)
    assert main(["replay", str(tmp_path / "r")]) == 1
    assert "deviates" in capsys.readouterr().err


def test_load_results_round_trips_every_field_of_a_trial(tmp_path):
    result = run_experiment(short("vehicle", trials=2, duration=2.0))
    write_results(result, tmp_path / "r", 0.0)
    back = load_results(tmp_path / "r")
    for name, run in result.runs.items():
        for a, b in zip(run.trials, back.runs[name].trials, strict=True):
            for f in ("times", "states", "reference", "reference_yaw", "inputs",
                      "applied_inputs", "disturbances", "measurements", "rotor_states",
                      "plant_states"):
                assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
            assert (a.status, a.trial, a.diagnostics, a.events) == \
                (b.status, b.trial, b.diagnostics, b.events)
