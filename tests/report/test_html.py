import os
import shutil
import subprocess
from pathlib import Path

import pytest

from quadilc.cli import main
from quadilc.report.palette import controller_colors

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-logging=stderr", "--v=0", "--dump-dom"]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("r")
    cfg = d / "small.toml"
    cfg.write_text("[reference]\ntype = 'circle'\n[grid]\nduration = 2.0\n"
                   "[experiment]\ntrials = 2\ncontrollers = ['mpc', 'mpc-ilc']\n")
    assert main(["run", str(cfg), "--out", str(d / "out")]) == 0
    return d / "out"


def test_report_is_one_self_contained_file(results):
    assert main(["report", str(results)]) == 0
    page = (results / "report.html").read_text()
    assert "mpc-ilc" in page and "<canvas" in page and "<svg" in page
    assert "http://" not in page and "https://" not in page and "src=" not in page


def test_report_renders_in_headless_chromium_without_console_errors(results, tmp_path):
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing; .ci/run installs it")
        pytest.skip("chromium not installed")
    main(["report", str(results)])
    proc = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
                           (results / "report.html").as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert 'data-rendered="yes"' in proc.stdout
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    assert console == []
    # the drawn chart: its axes are labelled with units, each controller in its palette colour
    dom = proc.stdout
    assert ">3-D RMSE (m)</text>" in dom and ">trial</text>" in dom
    for name, color in controller_colors(["mpc", "mpc-ilc"]).items():
        assert f'stroke="{color}"' in dom and f">{name}</text>" in dom
    assert "desired</span>" in dom and "trial 2 (mpc)</span>" in dom  # the path key


def test_report_refuses_a_directory_without_results(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json" in capsys.readouterr().err


def test_report_of_a_missing_directory(capsys):
    assert main(["report", str(Path("/nonexistent/dir"))]) == 2
