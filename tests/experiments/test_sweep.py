import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadilc.cli import main
from quadilc.experiments.sweep import SweepError, load_sweep, run_sweep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

TINY = f"""
name = "tiny"
base = "{CONFIGS / 'paper.toml'}"
[factors]
controller = ["mpc", "mpc-ilc"]
seed = [0, 1]
gust_intensity = [0.5]
trials = [2]
[overrides.grid]
duration = 1.0
"""


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_grid_and_random_task_lists(tiny, tmp_path):
    spec = load_sweep(tiny)
    assert len(spec.tasks) == 4
    assert [t.task_id for t in spec.tasks] == ["00000", "00001", "00002", "00003"]
    rnd = tmp_path / "rnd.toml"
    rnd.write_text(TINY.replace('name = "tiny"', 'name = "r"\nmode = "random"\nsamples = 3'))
    a, b = load_sweep(rnd), load_sweep(rnd)
    assert len(a.tasks) == 3 and a.tasks == b.tasks


def test_smoke_sweep_has_at_least_8_tasks():
    assert len(load_sweep(CONFIGS / "sweep-smoke.toml").tasks) >= 8


@pytest.mark.parametrize("patch,key", [("[factors]\n", "[factors]\ncolour = [1]\n"),
                                       ('"mpc", "mpc-ilc"', '"mpc", "nope"'),
                                       ('name = "tiny"', 'name = "tiny"\nbogus = 1')])
def test_bad_sweep_files_name_the_key(tiny, patch, key):
    tiny.write_text(TINY.replace(patch, key))
    with pytest.raises(SweepError, match=r"colour|nope|bogus"):
        load_sweep(tiny)


def test_resume_reruns_only_what_is_missing(tiny, tmp_path):
    spec = load_sweep(tiny)
    out = tmp_path / "out"
    run_sweep(spec, out, executor="sequential")
    full = (out / "results.csv").read_text()
    assert len(full.splitlines()) == 5 and full.startswith("task_id,")
    (out / "tasks" / "00002.json").unlink()
    rerun = []
    run_sweep(spec, out, executor="sequential", on_done=lambda row: rerun.append(row["task_id"]))
    assert rerun == ["00002"]
    assert (out / "results.csv").read_text() == full
    assert (out / "summary.csv").exists()


def test_refuses_foreign_and_corrupt_stores(tiny, tmp_path):
    spec = load_sweep(tiny)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(SweepError, match="refusing"):
        run_sweep(spec, foreign, executor="sequential")
    assert (foreign / "notes.txt").read_text() == "mine"
    out = tmp_path / "out"
    run_sweep(spec, out, executor="sequential")
    (out / "tasks" / "00001.json").write_text("{not json")
    with pytest.raises(SweepError, match="corrupt"):
        run_sweep(spec, out, executor="sequential")
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("seed = [0, 1]", "seed = [5, 6]"))
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(load_sweep(other), tmp_path / "out", executor="sequential")


def test_unreachable_scheduler_fails_fast(tiny, tmp_path, capsys):
    start = time.perf_counter()
    assert main(["sweep", str(tiny), "--out", str(tmp_path / "o"),
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert time.perf_counter() - start < 20
    assert "cannot reach" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing made for a sweep that could not run


def test_killed_dask_sweep_resumes_to_the_uninterrupted_rows(tiny, tmp_path):
    reference = tmp_path / "ref"
    run_sweep(load_sweep(tiny), reference, executor="sequential")
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "quadilc", "sweep", str(tiny), "--out", str(out)]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 600  # a cold cache compiles in every worker first
    while time.time() < deadline and not list((out / "tasks").glob("*.json")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = len(list((out / "tasks").glob("*.json")))
    assert 1 <= stored < 4  # killed mid-sweep
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert (out / "results.csv").read_text() == (reference / "results.csv").read_text()


def test_a_worker_dying_mid_task_is_rescheduled(tmp_path):
    from quadilc.experiments.sweep import _client

    marker = tmp_path / "died-once"

    def flaky(x):
        if not marker.exists():
            marker.write_text("x")
            os._exit(1)  # the worker process dies mid-task
        return x * 2

    client, cluster = _client(None)
    try:
        assert client.submit(flaky, 21, pure=False, retries=2).result(timeout=60) == 42
    finally:
        client.close()
        cluster.close()
    assert marker.exists()


def test_the_same_sweep_runs_on_an_existing_cluster(tiny, tmp_path):
    from dask.distributed import LocalCluster

    run_sweep(load_sweep(tiny), tmp_path / "local", executor="sequential")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        assert main(["sweep", str(tiny), "--out", str(tmp_path / "remote"),
                     "--scheduler", cluster.scheduler_address]) == 0
    assert ((tmp_path / "remote" / "results.csv").read_text()
            == (tmp_path / "local" / "results.csv").read_text())


MISMATCH = f"""
name = "mismatch"
base = "{CONFIGS / 'rigid-body.toml'}"
[factors]
controller = ["mpc"]
mass_mismatch = [1.25]
inertia_mismatch = [0.8]
motor_lag = [0.0, 0.05]
drag_scale = [0.0, 2.0]
trials = [1]
"""


def test_vehicle_factors_reach_the_flown_plant_and_the_model(tmp_path):
    from dataclasses import replace

    from quadilc.experiments.sweep import task_config

    p = tmp_path / "m.toml"
    p.write_text(MISMATCH)
    spec = load_sweep(p)
    assert len(spec.tasks) == 4
    nominal = task_config(spec.base, replace(spec.tasks[0], drag_scale=1.0)).scenario.params
    assert nominal.rotor_drag_coefficient > 0
    for task in spec.tasks:
        cfg = task_config(spec.base, task)
        plant = cfg.scenario.params
        assert plant.motor_time_constant == task.motor_lag
        assert plant.rotor_drag_coefficient == pytest.approx(
            task.drag_scale * nominal.rotor_drag_coefficient)
        assert plant.parasitic_drag == pytest.approx(
            tuple(task.drag_scale * c for c in nominal.parasitic_drag))
        assert cfg.model.mass == pytest.approx(1.25 * plant.mass)
        assert cfg.model.Ix == pytest.approx(0.8 * plant.Ixx)


def test_an_unswept_vehicle_factor_keeps_the_base_value(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text(MISMATCH.replace("motor_lag = [0.0, 0.05]\n", ""))
    assert {t.motor_lag for t in load_sweep(p).tasks} == {0.03}  # rigid-body.toml's lag


@pytest.mark.parametrize("patch,field", [("drag_scale = [0.0, 2.0]", "drag_scale = [-1.0]"),
                                         ("motor_lag = [0.0, 0.05]", "motor_lag = [-0.01]"),
                                         ("inertia_mismatch = [0.8]", "inertia_mismatch = [0]")])
def test_bad_vehicle_factors_are_refused_naming_the_factor(tmp_path, patch, field):
    p = tmp_path / "m.toml"
    p.write_text(MISMATCH.replace(patch, field))
    with pytest.raises(SweepError, match=r"^factors\." + field.split(" ")[0] + ": "):
        load_sweep(p)


def test_drag_on_the_paper_plant_is_refused_in_one_line(tiny):
    tiny.write_text(TINY.replace("trials = [2]", "trials = [2]\ndrag_scale = [2.0]"))
    with pytest.raises(SweepError, match=r"^task 00000: vehicle\.drag_scale: only for"):
        load_sweep(tiny)


def test_the_shipped_mismatch_sweep_varies_mass_inertia_lag_and_drag():
    spec = load_sweep(CONFIGS / "sweep-mismatch.toml")
    for factor in ("mass_mismatch", "inertia_mismatch", "motor_lag", "drag_scale"):
        assert len({getattr(t, factor) for t in spec.tasks}) >= 2, factor


@pytest.mark.parametrize("patch,message", [
    (("seed = [0, 1]", "seed = [-1]"), "factors.seed: values must be >= 0"),
    (("trials = [2]", "trials = [0]"), "factors.trials: values must be >= 1"),
    (("[overrides.grid]", "[overrides.experiment]\ntrials = 7\n[overrides.grid]"),
     "overrides.experiment.trials: set by the sweep's factors"),
    (("[overrides.grid]", "[overrides.experiment]\nfoo = 1\n[overrides.grid]"),
     "experiment.foo: unknown key"),
    (("seed = [0, 1]", "seed = [0, 0]"), r"factors.seed: a value is given twice"),
])
def test_a_sweep_names_the_field_it_refuses(tiny, patch, message):
    """The base's [experiment] is the base's but for what the factors set: a key it cannot
    hold is refused, a factor's key set by an override too (it would be silently replaced)."""
    from quadilc.experiments.config import ConfigError

    tiny.write_text(TINY.replace(*patch))
    with pytest.raises((SweepError, ConfigError), match=message):
        load_sweep(tiny)
