"""Sweeps: divergence never counts as success; the store is tied to its base scenario and never
overwrites a user's file; Ctrl-C, a non-Dask listener and a cluster without workers each end
in one line within a bounded time."""

import csv
import http.server
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from quadilc.cli import main
from quadilc.experiments.sweep import SweepError, load_sweep, run_sweep, summarize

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


#: seeds of the interrupted sweep (two controllers each)
INTERRUPTED_SEEDS = 12


def _rows(path):
    return list(csv.DictReader(io.StringIO(Path(path).read_text())))


def _row(status="completed", rmse=0.005, reached=1, diverged=0, stopped=0, seed=0):
    return {"task_id": f"{seed:05d}", "controller": "mpc-ilc", "seed": seed,
            "disturbance_scale": 1.0, "gust_intensity": 0.0, "mass_mismatch": 1.0,
            "inertia_mismatch": 1.0, "motor_lag": 0.0, "drag_scale": 1.0, "trials": 2,
            "status_last": status, "horizon_last_s": 1.0 if status == "completed" else 0.08,
            "rmse_x": rmse, "rmse_y": rmse, "rmse_z": rmse, "rmse_3d_first": rmse,
            "rmse_3d_last": rmse, "diverged_trials": diverged, "stopped_trials": stopped,
            "trials_to_threshold": reached}


def test_statistics_keep_prefix_rmses_out_of_the_means():
    rows = [_row(rmse=0.004, reached=1, seed=0), _row(rmse=0.008, reached=2, seed=1),
            _row("diverged", rmse=0.0012, reached="", diverged=2, seed=2),
            _row("stopped", rmse=0.0001, reached="", stopped=1, seed=3)]
    (s,) = summarize(rows)
    assert s["tasks"] == 4 and s["completed_tasks"] == 2
    assert s["rmse_mean"] == pytest.approx(0.006) and s["rmse_std"] == pytest.approx(0.002)
    assert s["rmse_cvar10"] == pytest.approx(0.008)
    assert s["prefix_rmse_mean"] == pytest.approx(0.00065)
    assert s["diverged_fraction"] == pytest.approx(2 / 8)
    assert s["stopped_fraction"] == pytest.approx(1 / 8)
    assert s["reached_fraction"] == pytest.approx(0.5)
    assert s["trials_to_threshold_mean"] == pytest.approx(1.5)
    (none,) = summarize(rows[2:])
    assert none["rmse_mean"] == "" and none["completed_tasks"] == 0
    assert none["reached_fraction"] == 0 and none["trials_to_threshold_mean"] == ""


def test_a_sweep_whose_every_trial_diverges_reaches_nothing(tmp_path):
    f = tmp_path / "div.toml"
    f.write_text(TINY.replace('controller = ["mpc", "mpc-ilc"]', 'controller = ["mpc-ilc"]')
                 .replace("seed = [0, 1]", "seed = [0]")
                 + "[overrides.bounds]\nmax_position_error = 0.002\n")
    run_sweep(load_sweep(f), tmp_path / "o", executor="sequential")
    (task,) = _rows(tmp_path / "o" / "results.csv")
    assert task["status_last"] == "diverged" and float(task["horizon_last_s"]) < 1.0
    assert task["diverged_trials"] == "2" and task["trials_to_threshold"] == ""
    assert float(task["rmse_3d_last"]) < 0.01  # the flown prefix looks fine: it must not count
    (summ,) = _rows(tmp_path / "o" / "summary.csv")
    assert summ["reached_fraction"] == "0" and summ["diverged_fraction"] == "1"
    assert summ["rmse_mean"] == "" and float(summ["prefix_rmse_mean"]) > 0
    assert summ["completed_tasks"] == "0"


def test_the_store_is_tied_to_the_base_scenarios_content(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text((CONFIGS / "paper.toml").read_text())
    sweep = tmp_path / "s.toml"
    sweep.write_text(TINY.replace(str(CONFIGS / "paper.toml"), str(base))
                     .replace("[overrides.grid]\nduration = 1.0\n", ""))
    base.write_text(base.read_text().replace("duration = 20.0", "duration = 1.0"))
    first = load_sweep(sweep)
    run_sweep(first, tmp_path / "o", executor="sequential")
    base.write_text(base.read_text().replace("duration = 1.0", "duration = 2.0"))
    second = load_sweep(sweep)  # same sweep file, same tasks, another base grid
    assert [t for t in second.tasks] == [t for t in first.tasks]
    assert second.digest != first.digest
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(second, tmp_path / "o", executor="sequential")


def test_tables_edited_by_a_user_are_not_overwritten(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(TINY.replace('controller = ["mpc", "mpc-ilc"]', 'controller = ["pid"]'))
    spec = load_sweep(f)
    out = tmp_path / "o"
    run_sweep(spec, out, executor="sequential")
    info = json.loads((out / "sweep.json").read_text())
    assert {"results.csv", "summary.csv", "rmse_vs_seed.png"} <= set(info["files"])
    run_sweep(spec, out, executor="sequential")  # its own files: rebuilt freely
    (out / "summary.csv").write_text("my annotated copy")
    with pytest.raises(SweepError, match="summary.csv: not as quadilc wrote it"):
        run_sweep(spec, out, executor="sequential")
    assert (out / "summary.csv").read_text() == "my annotated copy"
    assert not [p for p in os.listdir(out) if p.endswith(".tmp") or ".tmp." in p]
    # with a task left to fly, the edited table is refused before it flies
    (out / "tasks" / "00001.json").unlink()
    with pytest.raises(SweepError, match="summary.csv: not as quadilc wrote it"):
        run_sweep(spec, out, executor="sequential")
    assert not (out / "tasks" / "00001.json").exists()


def test_store_files_follow_the_umask(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(TINY.replace('controller = ["mpc", "mpc-ilc"]', 'controller = ["pid"]')
                 .replace("seed = [0, 1]", "seed = [0]"))
    old = os.umask(0o022)
    try:
        run_sweep(load_sweep(f), tmp_path / "o", executor="sequential")
    finally:
        os.umask(old)
    for p in ("sweep.json", "results.csv", "summary.csv", "tasks/00000.json"):
        assert (tmp_path / "o" / p).stat().st_mode & 0o777 == 0o644, p


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_a_listener_that_is_not_dask_fails_within_the_connect_timeout(tiny, tmp_path, capsys):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        start = time.monotonic()
        assert main(["sweep", str(tiny), "--out", str(tmp_path / "o"), "--scheduler",
                     f"tcp://127.0.0.1:{server.server_address[1]}",
                     "--connect-timeout", "2"]) == 2
        assert time.monotonic() - start < 15
    finally:
        server.shutdown()
    err = capsys.readouterr().err.strip()
    assert "--scheduler: cannot reach a Dask scheduler" in err and "within 2 s" in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("flag", ["--connect-timeout", "--worker-timeout"])
@pytest.mark.parametrize("value", ["0", "nan", "-3", "inf"])
def test_timeouts_are_checked(tiny, tmp_path, capsys, flag, value):
    assert main(["sweep", str(tiny), "--out", str(tmp_path / "o"), flag, value]) == 2
    assert flag in capsys.readouterr().err


def test_a_cluster_without_workers_fails_within_the_worker_timeout(tiny, tmp_path, capsys):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        start = time.monotonic()
        assert main(["sweep", str(tiny), "--out", str(tmp_path / "o"), "--scheduler",
                     cluster.scheduler_address, "--worker-timeout", "2"]) == 2
        assert time.monotonic() - start < 30
    err = capsys.readouterr().err.strip()
    assert "has had no worker for 2 s with 4 tasks pending" in err
    assert len(err.splitlines()) == 1
    assert (tmp_path / "o" / "results.csv").read_text().count("\n") == 1  # header, consistent


def _cluster_helpers():
    """Pids of the embedded-cluster helper processes (they run a known script)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if b"until the sweep closes the pipe" in (d / "cmdline").read_bytes():
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def test_ctrl_c_prints_one_line_and_leaves_the_store_consistent(tmp_path):
    # enough tasks that the interrupt lands while the sweep runs: the four of TINY can all
    # finish between the first stored task and the signal
    tiny = tmp_path / "longer.toml"
    tiny.write_text(TINY.replace("seed = [0, 1]", f"seed = {list(range(INTERRUPTED_SEEDS))}")
                    .replace("trials = [2]", "trials = [3]"))
    reference = tmp_path / "ref"
    run_sweep(load_sweep(tiny), reference, executor="sequential")
    before = set(_cluster_helpers())
    out = tmp_path / "int"
    cmd = [sys.executable, "-m", "quadilc", "sweep", str(tiny), "--out", str(out)]
    # a session of its own, signalled as a terminal does: the whole process group; with
    # SIGINT handled by default whatever this suite inherited (a job started in the
    # background by a shell without job control ignores it, and so would the sweep)
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 600  # a cold cache compiles in every worker first
    while time.time() < deadline and not list((out / "tasks").glob("*.json")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    # through a pipe: one progress line per finished task, then the one line of the Ctrl-C
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("task ")]
    assert len(lines) == 1 and lines[0].startswith("quadilc: interrupted; "), err
    stored = sorted(p.stem for p in (out / "tasks").glob("*.json"))
    assert f"{len(stored)} of {2 * INTERRUPTED_SEEDS} tasks stored" in lines[0]
    assert [r["task_id"] for r in _rows(out / "results.csv")] == stored  # tables match store
    time.sleep(1)
    assert set(_cluster_helpers()) <= before  # the cluster went with it
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    assert (out / "results.csv").read_text() == (reference / "results.csv").read_text()


def test_temporaries_of_a_killed_sweep_are_cleaned_and_only_those(tmp_path):
    f = tmp_path / "t.toml"
    f.write_text(TINY.replace('controller = ["mpc", "mpc-ilc"]', 'controller = ["pid"]')
                 .replace("seed = [0, 1]", "seed = [0]"))
    spec = load_sweep(f)
    out = tmp_path / "o"
    run_sweep(spec, out, executor="sequential")
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    dead, alive = proc.pid, os.getppid()
    stale = [out / f".results.csv.{dead}-0123abcd.tmp", out / "tasks" / f".00000.json."
             f"{dead}-89abcdef.tmp", out / f".rmse_vs_seed.png.{dead}-00000000.tmp.png"]
    kept = [out / f".summary.csv.{alive}-0123abcd.tmp", out / "notes.tmp"]
    for p in stale + kept:
        p.write_text("x")
    run_sweep(spec, out, executor="sequential")
    assert not any(p.exists() for p in stale) and all(p.exists() for p in kept)


def test_an_uncreatable_store_is_one_line(tmp_path, capsys):
    f = tmp_path / "t.toml"
    f.write_text(TINY)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["sweep", str(f), "--out", str(blocker / "sub"), "--sequential"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("quadilc: error: --out ") and len(err.splitlines()) == 1
