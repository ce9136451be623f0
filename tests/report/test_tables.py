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
    assert "flown part only" in lines[-1]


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
