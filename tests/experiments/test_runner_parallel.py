"""Controllers flown side by side in forked workers give the serial result, bit for bit."""

import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import pytest

from quadilc.experiments.config import load_config
from quadilc.experiments.runner import run_experiment

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
ARRAYS = ("times", "states", "reference", "inputs", "applied_inputs", "disturbances",
          "measurements", "rotor_states", "plant_states")


def short(controllers=("pid", "mpc-ilc", "mpc"), trials=2, duration=1.0):
    cfg = load_config(CONFIGS / "paper.toml")
    grid = dataclasses.replace(cfg.scenario.grid, duration=duration)
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, grid=grid),
                               controllers=tuple(controllers), trials=trials)


def test_side_by_side_is_the_serial_flight_in_configuration_order(tmp_path):
    cfg = short()
    seen, landed = [], []

    def setup(name, ctl):  # runs in the worker
        (tmp_path / f"{name}.started").write_text(str(os.getpid()))
        if name == "mpc-ilc":  # handed out first: hold it until another worker has one,
            deadline = time.monotonic() + 60  # so both must share the work however
            while len(list(tmp_path.glob("*.started"))) < 2:  # slowly the second forks
                assert time.monotonic() < deadline, "the second worker never took a task"
                time.sleep(0.01)

    def finish(name, ctl):  # runs in the worker: what it keeps goes to disk
        (tmp_path / f"{name}.pid").write_text(str(os.getpid()))

    serial = run_experiment(cfg)
    side = run_experiment(cfg, lambda n, t: seen.append((n, t.trial)), setup=setup,
                          finish=finish, workers=2,
                          landed=lambda r: landed.append(sorted(r.runs)))
    assert list(side.runs) == list(cfg.controllers) == list(serial.runs)
    for name in cfg.controllers:
        a, b = serial.runs[name].trials, side.runs[name].trials
        assert [t.trial for t in b] == [0, 1]
        for ta, tb in zip(a, b, strict=True):
            for key in ARRAYS:
                assert np.array_equal(getattr(ta, key), getattr(tb, key)), (name, key)
            assert ta.status == tb.status and ta.diagnostics == tb.diagnostics
    # every trial reported here as it landed, in each controller's own order
    assert sorted(seen) == [(n, j) for n in sorted(cfg.controllers) for j in range(2)]
    for name in cfg.controllers:
        assert [j for n, j in seen if n == name] == [0, 1]
    assert landed == [sorted(cfg.controllers)]
    pids = {int((tmp_path / f"{n}.pid").read_text()) for n in cfg.controllers}
    assert os.getpid() not in pids and len(pids) == 2  # two workers shared the three


def test_a_worker_error_is_raised_here_with_its_message():
    def setup(name, ctl):
        if name == "mpc":
            raise ValueError("no memory for mpc")

    with pytest.raises(ValueError, match="no memory for mpc"):
        run_experiment(short(("pid", "mpc"), trials=1), setup=setup, workers=2)


def test_a_worker_that_dies_is_reported_not_waited_for():
    def setup(name, ctl):
        if name == "mpc":
            os._exit(3)  # as if killed: no message, no exception

    with pytest.raises(RuntimeError, match="exit code 3"):
        run_experiment(short(("pid", "mpc"), trials=1), setup=setup, workers=2)


def test_the_command_line_flies_side_by_side_only_on_cpus_other_work_leaves_idle(monkeypatch):
    from quadilc.experiments import runner

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    since = (100.0, 50.0, 3.0)  # wall s, machine busy CPU-s, own CPU-s
    # one second later: (machine busy, own) -> workers
    for busy, own, workers in ((50.1, 3.0, 2), (51.0, 3.0, 1), (51.0, 4.0, 2), (52.0, 4.0, 1),
                               (51.9, 3.0, 1), (50.4, 3.0, 2)):
        monkeypatch.setattr(runner, "_cpu_ticks", lambda b=busy, o=own: (101.0, b, o))
        assert runner.default_workers(since) == workers, (busy, own)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setattr(runner, "_cpu_ticks", lambda: (102.0, 55.2, 3.0))
    assert runner.default_workers(since) == 5  # 2.6 CPUs of 8 busy
    # off Linux: the 1-minute load average
    monkeypatch.setattr(runner, "_cpu_ticks", lambda: None)
    monkeypatch.setattr(os, "getloadavg", lambda: (2.6, 0.0, 0.0))
    assert runner.default_workers(None) == 5


def test_the_idle_reading_counts_this_process_out():
    from quadilc.experiments import runner

    since = runner._cpu_ticks()
    end = time.process_time() + 0.4
    while time.process_time() < end:  # a CPU busy here, in this process
        pass
    now = runner._cpu_ticks()
    own = now[2] - since[2]
    assert own > 0.35 and now[1] - since[1] >= own - 0.05  # the machine saw it too


def test_workers_start_on_different_feedback_laws_learning_ones_first():
    """On a cold kernel cache two workers flying the same feedback law compile its kernels
    twice: the order hands out one controller of each law in turn, learning ones first."""
    from quadilc.experiments.registry import LEARNING
    from quadilc.experiments.runner import _kernel_family, _schedule

    names = ["pid", "mpc", "mpc-ilc", "mpc-ilc-paper", "smc-ilc", "robust-ilc"]
    order = _schedule(names)
    assert sorted(order) == sorted(names)
    assert set(order[:4]) == {n for n in names if n in LEARNING}
    families = [_kernel_family(n) for n in order]
    assert families[0] != families[1] and len(set(families[:3])) == 3
    assert order.index("mpc-ilc") < order.index("mpc-ilc-paper")  # within a law: as given
    assert _kernel_family("mpc-ilc") == _kernel_family("mpc") != _kernel_family("pid")
