"""Results directories: written whole, listed in a manifest, nothing foreign ever touched."""

import json
import os
import stat
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fakes import fake, trial

from quadilc.cli import main
from quadilc.report.store import (
    MANIFEST,
    MARKER,
    FileRecord,
    Manifest,
    ResultsDirError,
    load_results,
    reserve,
    updating,
    write_results,
)
from quadilc.sim.result import ExitKind


def _tree(d):
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))


def test_a_fresh_directory_lists_every_file_it_holds(tmp_path):
    out = write_results(fake(), tmp_path / "a" / "b", 1.0)
    man = Manifest.read(out)
    assert man is not None and man.complete
    files = {p for p in _tree(out) if (out / p).is_file()} - {MANIFEST}
    assert set(man.files) == files == {"rmse.csv", "summary.json", "logs/pid.npz",
                                       "logs/mpc-ilc.npz"}
    for rel, (rec,) in man.files.items():
        assert rec == FileRecord.of(out / rel)
    assert os.listdir(tmp_path / "a") == ["b"]  # no staging left behind


def test_rmse_csv_says_how_each_trial_ended(tmp_path):
    res = fake(names=("pid",), trials=2)
    res.runs["pid"].trials[1] = trial(1, kind=ExitKind.DIVERGED)
    out = write_results(res, tmp_path / "r", 1.0)
    rows = (out / "rmse.csv").read_text().splitlines()
    assert rows[0] == "controller,iteration,rmse_x,rmse_y,rmse_z,status,horizon_s"
    assert rows[1].endswith(",completed,0.06") and rows[2].endswith(",diverged,0.06")


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_permissions_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        out = write_results(fake(), tmp_path / "r", 1.0)
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE((out / "logs").stat().st_mode) == 0o777 & ~umask
    for rel in ("rmse.csv", "summary.json", MANIFEST, "logs/pid.npz"):
        assert stat.S_IMODE((out / rel).stat().st_mode) == 0o666 & ~umask, rel


def test_an_empty_directory_made_beforehand_is_written_into(tmp_path):
    out = tmp_path / "made"
    out.mkdir()
    inode = out.stat().st_ino
    write_results(fake(), out, 1.0)
    assert (out / "rmse.csv").is_file() and out.stat().st_ino == inode


def test_quadilc_results_are_replaced_and_its_old_files_removed(tmp_path):
    out = tmp_path / "r"
    write_results(fake(names=("pid", "mpc")), out, 1.0)
    write_results(fake(names=("pid",), seed=1), out, 2.0)
    assert not (out / "logs" / "mpc.npz").exists()
    assert set(Manifest.read(out).files) == {"rmse.csv", "summary.json", "logs/pid.npz"}
    assert np.array_equal(load_results(out).runs["pid"].trials[0].states,
                          fake(names=("pid",), seed=1).runs["pid"].trials[0].states)


@pytest.mark.parametrize("intruder", ["thesis.tex", "summary.json", "logs/notes.txt",
                                      "drafts/"])
def test_anything_quadilc_did_not_write_is_refused_and_kept(tmp_path, intruder):
    out = tmp_path / "r"
    write_results(fake(), out, 1.0)
    before = {p: (out / p).read_bytes() for p in _tree(out) if (out / p).is_file()}
    if intruder.endswith("/"):
        (out / intruder).mkdir()
    else:
        (out / intruder).write_text("mine")
    with pytest.raises(ResultsDirError, match="refusing") as info:
        write_results(fake(seed=1), out, 1.0)
    assert intruder.rstrip("/") in str(info.value) and "\n" not in str(info.value)
    if not intruder.endswith("/"):
        assert (out / intruder).read_text() == "mine"
    for p, data in before.items():
        if p != intruder:
            assert (out / p).read_bytes() == data


def test_a_summary_json_alone_is_not_a_results_directory(tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "thesis.tex").write_text("draft")
    with pytest.raises(ResultsDirError, match="did not write"):
        reserve(out)
    assert sorted(os.listdir(out)) == ["summary.json", "thesis.tex"]
    assert (out / "thesis.tex").read_text() == "draft"


def test_a_changed_file_or_a_link_is_refused(tmp_path):
    out = tmp_path / "r"
    write_results(fake(), out, 1.0)
    (out / "rmse.csv").write_text("my edits")
    with pytest.raises(ResultsDirError, match="rmse.csv changed"):
        reserve(out)
    assert (out / "rmse.csv").read_text() == "my edits"
    other = tmp_path / "s"
    write_results(fake(), other, 1.0)
    (other / "link").symlink_to(tmp_path)
    with pytest.raises(ResultsDirError, match="link"):
        reserve(other)


def test_a_foreign_manifest_does_not_make_a_directory_quadilcs(tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / MANIFEST).write_text(json.dumps({"files": {}}))
    with pytest.raises(ResultsDirError, match="manifest.json, which quadilc did not write"):
        reserve(out)


def test_bad_destinations_are_refused_in_one_line(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    for out, why in ((f, "not a directory"), (f / "sub", "is not a directory"),
                     ("/proc/quadilc-no/such", "cannot create")):
        with pytest.raises(ResultsDirError, match=why) as info:
            reserve(out)
        assert "\n" not in str(info.value) and str(info.value).startswith("--out ")
    assert f.read_text() == "x"


def test_a_reservation_released_unused_leaves_nothing(tmp_path):
    with reserve(tmp_path / "a" / "b" / "c") as r:
        assert r.staging.is_dir() and (r.staging / MARKER).is_file()
    assert list(tmp_path.iterdir()) == []  # the parents it made are gone too
    out = tmp_path / "r"
    write_results(fake(), out, 1.0)
    with reserve(out):
        pass
    assert sorted(Manifest.read(out).files) == sorted(
        p for p in _tree(out) if (out / p).is_file() and p != MANIFEST)


def _dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _staging(where, name, pid):
    d = where / name
    d.mkdir()
    (d / MARKER).write_text(json.dumps({"pid": pid, "host": os.uname().nodename,
                                        "started": 0}))
    (d / "rmse.csv").write_text("half written")
    return d


def test_stale_staging_directories_of_quadilc_are_cleaned(tmp_path):
    import socket

    assert socket.gethostname() == os.uname().nodename
    pid = _dead_pid()
    sibling = _staging(tmp_path, f".r.quadilc-partial-{pid}-abcd", pid)
    write_results(fake(), tmp_path / "r", 1.0)
    assert not sibling.exists()
    inside = _staging(tmp_path / "r", f".quadilc-partial-{pid}-abcd", pid)
    write_results(fake(), tmp_path / "r", 1.0)
    assert not inside.exists()
    assert sorted(os.listdir(tmp_path)) == ["r"]


def test_a_live_writer_or_an_unmarked_lookalike_is_left_alone(tmp_path):
    out = tmp_path / "r"
    write_results(fake(), out, 1.0)
    live = _staging(out, f".quadilc-partial-{os.getppid()}-abcd", os.getppid())
    with pytest.raises(ResultsDirError, match=f"another quadilc \\(pid {os.getppid()}\\)"):
        reserve(out)
    assert (live / "rmse.csv").exists()
    live.rename(out / ".quadilc-partial-mine")
    (out / ".quadilc-partial-mine" / MARKER).unlink()
    with pytest.raises(ResultsDirError, match="did not write"):
        reserve(out)
    assert (out / ".quadilc-partial-mine" / "rmse.csv").exists()


def test_results_round_trip_every_logged_field(tmp_path):
    res = fake()
    res.runs["pid"].trials[1] = trial(1, kind=ExitKind.STOPPED)
    back = load_results(write_results(res, tmp_path / "r", 1.0))
    assert (back.name, back.raw_config, back.trials, back.seed) == (
        res.name, res.raw_config, res.trials, res.seed)
    for name, run in res.runs.items():
        assert back.runs[name].wall_time == run.wall_time
        for a, b in zip(run.trials, back.runs[name].trials, strict=True):
            for f in ("times", "states", "reference", "reference_yaw", "inputs",
                      "applied_inputs", "disturbances"):
                assert np.array_equal(getattr(a, f), getattr(b, f)), f
            assert (a.status, a.trial, a.diagnostics, a.events) == (
                b.status, b.trial, b.diagnostics, b.events)


def test_damaged_logs_are_reported_not_raised(tmp_path, capsys):
    out = write_results(fake(), tmp_path / "r", 1.0)
    log = out / "logs" / "pid.npz"
    log.write_bytes(log.read_bytes()[:200])
    with pytest.raises(ResultsDirError, match="logs/pid.npz changed"):
        load_results(out)
    for cmd in ("report", "plot"):
        assert main([cmd, str(out)]) == 2
        err = capsys.readouterr().err
        assert "corrupt" in err and len(err.strip().splitlines()) == 1
    # even when the manifest agrees with the damage (written by a broken disk, say)
    man = Manifest.read(out)
    files = dict(man.files)
    files["logs/pid.npz"] = (FileRecord.of(log),)
    (out / MANIFEST).write_text(Manifest(files).to_json())
    with pytest.raises(ResultsDirError, match="corrupt results") as info:
        load_results(out)
    assert "\n" not in str(info.value)
    with pytest.raises(zipfile.BadZipFile):
        np.load(log)["trial0_states"]


def test_an_interrupted_update_reads_as_incomplete_but_can_be_replaced(tmp_path):
    out = write_results(fake(), tmp_path / "r", 1.0)
    man = Manifest.read(out)
    (out / MANIFEST).write_text(Manifest(man.files, complete=False).to_json())
    with pytest.raises(ResultsDirError, match="incomplete"):
        load_results(out)
    write_results(fake(seed=2), out, 1.0)
    assert Manifest.read(out).complete and load_results(out).runs


def test_updates_add_files_and_keep_the_directory_quadilcs(tmp_path):
    out = write_results(fake(), tmp_path / "r", 1.0)
    with updating(out) as staging:
        (staging / "extra.png").write_bytes(b"png")
    assert (out / "extra.png").read_bytes() == b"png"
    assert "extra.png" in Manifest.read(out).files and "rmse.csv" in Manifest.read(out).files
    with updating(out) as staging:
        (staging / "extra.png").write_bytes(b"png 2")
    assert (out / "extra.png").read_bytes() == b"png 2"
    (out / "extra.png").write_bytes(b"edited by hand")
    with pytest.raises(ResultsDirError, match="extra.png changed"), updating(out) as staging:
        (staging / "extra.png").write_bytes(b"png 3")
    assert (out / "extra.png").read_bytes() == b"edited by hand"
    assert not [p for p in os.listdir(out) if p.startswith(".quadilc")]


def test_bad_out_is_refused_before_the_flight(tmp_path, monkeypatch, capsys):
    import quadilc.experiments.runner as runner

    def no_flight(*a, **k):
        raise AssertionError("flew before checking --out")

    monkeypatch.setattr(runner, "run_experiment", no_flight)
    cfg = tmp_path / "small.toml"
    cfg.write_text("[grid]\nduration = 1.0\n[experiment]\ntrials = 1\ncontrollers = ['pid']\n")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    f = tmp_path / "file"
    f.write_text("x")
    for out in (".", str(f), str(f / "sub")):
        for cmd in (["run", str(cfg), "--out", out], ["reproduce", "--out", out]):
            assert main(cmd) == 2
            err = capsys.readouterr().err
            assert "--out" in err and len(err.strip().splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == ["file", "notes.txt", "small.toml"]



def test_reading_a_directory_that_is_not_results_says_what_is_missing(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ResultsDirError, match="no summary.json"):
        load_results(empty)
    (empty / "summary.json").write_text("{}")
    with pytest.raises(ResultsDirError, match="no quadilc manifest"):
        load_results(empty)
