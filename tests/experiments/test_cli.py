import json
import subprocess
import sys
from pathlib import Path

import pytest

from quadilc.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.toml")))
def test_every_shipped_config_checks(name, capsys):
    assert main(["check", str(CONFIGS / name)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.parametrize("text,key", [
    ("[grid]\nduratoin = 1.0\n", "grid.duratoin"),
    ("[grid]\nduration = nan\n", "duration"),
    ("[grid]\nduration = 'x'\n", "grid.duration"),
    ("[grid]\nduration = 1.005\n", "duration"),
    ("[vehicle]\nmass = -1.0\n", "mass"),
    ("[experiment]\ncontrollers = ['nope']\n", "experiment.controllers"),
    ("[reference]\ntype = 'circle'\nradiuss = 2\n", "radiuss"),
    ("[disturbance]\ntype = 'paper'\ngains = [1, 2]\n", "gains"),
    ("[grid\n", "invalid TOML"),
])
def test_bad_configs_give_one_line_naming_the_key(tmp_path, capsys, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["check", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert key in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_missing_file(capsys):
    assert main(["check", "/nonexistent/x.toml"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_run_writes_results_atomically_and_plot_redraws(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text("[reference]\ntype = 'circle'\n[grid]\nduration = 2.0\n"
                   "[experiment]\ntrials = 2\ncontrollers = ['mpc', 'mpc-ilc']\n")
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    rows = (out / "rmse.csv").read_text().splitlines()
    assert rows[0] == "controller,iteration,rmse_x,rmse_y,rmse_z,status,horizon_s"
    assert len(rows) == 5 and rows[1].endswith(",completed,2")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controllers"]["mpc-ilc"]["trials"][1]["status"] == "completed"
    for png in ("path3d.png", "error.png", "convergence.png", "inputs.png", "learning.png"):
        assert (out / png).stat().st_size > 1000
    (out / "convergence.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "convergence.png").exists()
    assert not any(p.name.startswith(".out.partial") for p in tmp_path.iterdir())


def test_refuses_a_directory_holding_something_else(tmp_path, capsys):
    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    cfg = tmp_path / "small.toml"
    cfg.write_text("[grid]\nduration = 1.0\n[experiment]\ntrials = 1\ncontrollers = ['pid']\n")
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    assert (out / "thesis.tex").read_text() == "keep me"
    assert "refusing" in capsys.readouterr().err


def test_module_entry_point_reports_errors_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "quadilc", "check", str(tmp_path / "no.toml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
