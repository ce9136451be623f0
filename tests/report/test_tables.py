"""Printed tables: a trial that did not complete never reads as a plain RMSE figure."""

import subprocess
import sys

from fakes import fake, trial

from quadilc.report.tables import convergence_table, rmse_table
from quadilc.sim.result import ExitKind


def _diverged_last():
    res = fake(names=("pid", "mpc-ilc"), trials=2)
    res.runs["mpc-ilc"].trials[1] = trial(1, kind=ExitKind.DIVERGED)
    return res


def test_rmse_table_marks_a_diverged_lasttrial():
    lines = rmse_table(_diverged_last()).splitlines()
    pid = next(line for line in lines if line.startswith("pid "))
    ilc = next(line for line in lines if line.startswith("mpc-ilc "))
    assert "completed" in pid and "(" not in pid
    assert "diverged at 0.05 s" in ilc and ilc.count(")d") == 3
    assert "flown part only" in lines[-2] and lines[-1].startswith("setting: ")


def test_convergence_table_marks_each_trial_that_did_not_complete():
    res = _diverged_last()
    res.runs["pid"].trials[0] = trial(0, kind=ExitKind.STOPPED)
    lines = convergence_table(res).splitlines()
    pid = next(line for line in lines if line.startswith("pid "))
    ilc = next(line for line in lines if line.startswith("mpc-ilc "))
    assert pid.split()[1].endswith(")s") and "(" not in pid.split()[2]
    assert "(" not in ilc.split()[1] and ilc.split()[2].endswith(")d")
    assert "flown part only" in lines[-1]
    assert "flown part only" not in convergence_table(fake())


def test_report_store_and_tables_import_nothing_from_experiments():
    code = ("import sys, quadilc.report.store, quadilc.report.tables, quadilc.results; "
            "bad = [m for m in sys.modules if m.startswith('quadilc.experiments')]; "
            "assert not bad, bad")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_the_setting_line_says_how_the_run_compares_with_the_papers():
    from quadilc.report.tables import setting

    literal = {"vehicle": {"preset": "paper-literal"},
               "disturbance": {"type": "paper", "gains": [1, 1, 1, 1, 1, 1]}}
    assert "paper's own" in setting(literal) and "unrealizable" in setting(literal)
    scaled = {"vehicle": {"preset": "paper"},
              "disturbance": {"type": "sum", "parts": [
                  {"type": "paper", "gains": [0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011]},
                  {"type": "dryden", "intensity": 1.0}]}}
    line = setting(scaled)
    assert "scaled per channel by [0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011]" in line
    assert "not this one" in line and "rotors bounded" in line


def test_the_peaks_table_shows_tilt_thrust_sign_and_moments():
    from types import SimpleNamespace

    import numpy as np

    from quadilc.report.tables import peaks_table

    states = np.zeros((3, 12))
    states[1, 4] = np.radians(80.0)
    inputs = np.array([[5.0, 1.0, -300.0, 0.1], [-2.5, 2.0, 3.0, -0.2]])
    run = SimpleNamespace(trials=[SimpleNamespace(states=states, applied_inputs=inputs)])
    row = peaks_table({"mpc-ilc": run}).splitlines()[2].split()
    assert row[0] == "mpc-ilc" and float(row[1]) == 80.0
    assert (float(row[2]), float(row[3])) == (-2.5, 5.0) and row[-3:] == ["thrust", "<", "0"]
    assert float(row[5]) == 300.0
