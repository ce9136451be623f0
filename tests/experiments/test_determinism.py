"""The same config and seed give bit-identical results: across runs, and local vs Dask."""

import dataclasses
from pathlib import Path

import numpy as np

from quadilc.experiments.config import load_config
from quadilc.experiments.runner import run_experiment
from quadilc.experiments.sweep import load_sweep, run_sweep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_two_runs_of_a_stochastic_scenario_are_bit_identical():
    cfg = load_config(CONFIGS / "realistic.toml")
    grid = dataclasses.replace(cfg.scenario.grid, duration=3.0)
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, grid=grid),
                              controllers=("mpc-ilc",), trials=3)
    a, b = run_experiment(cfg).runs["mpc-ilc"], run_experiment(cfg).runs["mpc-ilc"]
    for ta, tb in zip(a.trials, b.trials, strict=True):
        assert np.array_equal(ta.states, tb.states) and np.array_equal(ta.inputs, tb.inputs)
    # and the gust really is different from trial to trial
    assert not np.array_equal(a.trials[0].disturbances, a.trials[1].disturbances)


def test_local_and_dask_execution_store_identical_task_results(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{CONFIGS / "realistic.toml"}"\n[factors]\n'
                     'controller = ["mpc-ilc"]\nseed = [3, 4]\ntrials = [2]\n'
                     '[overrides.grid]\nduration = 1.0\n')
    spec = load_sweep(sweep)
    run_sweep(spec, tmp_path / "local", executor="sequential")
    run_sweep(spec, tmp_path / "dask")
    for t in spec.tasks:
        local = (tmp_path / "local" / "tasks" / f"{t.task_id}.json").read_text()
        remote = (tmp_path / "dask" / "tasks" / f"{t.task_id}.json").read_text()
        assert local == remote
