"""Tables of an experiment: the paper-style RMSE table and the per-trial convergence.

A trial that did not complete (diverged, crashed, or stopped by the safety bound) is never
shown as a plain figure: its RMSE covers only the flown part, so it is printed in parentheses
with the status beside it, and a note says so.
"""

from __future__ import annotations

from quadilc.results import ExperimentResult
from quadilc.sim.result import TrialResult

#: The paper's RMSE after five iterations (m).
PAPER_TABLE = {"mpc-ilc": (0.05, 0.04, 0.02), "smc-ilc": (0.12, 0.10, 0.08),
               "robust-ilc": (0.15, 0.13, 0.10)}

PREFIX_NOTE = ("(...): RMSE over the flown part only; that trial did not complete "
               "(d diverged, c crashed, s stopped)")


def _status(t: TrialResult) -> str:
    if t.status.ok:
        return "completed"
    return f"{t.status.kind.value} at {t.status.time:.2f} s"


def _cell(value: float, t: TrialResult, width: int = 11) -> str:
    if t.status.ok:
        return f"{value:{width}.4f} "
    return f"({value:.4f}){t.status.kind.value[0]}".rjust(width + 1)


def rmse_table(result: ExperimentResult) -> str:
    """Text table of the RMSE at the last trial beside the paper's figures."""
    n = result.trials
    head = (f"{f'RMSE at trial {n} (m)':<22}" + "".join(f"{a:>11} " for a in "xyz")
            + f"  {'status':<20}   paper x   paper y   paper z")
    lines = [head, "-" * len(head)]
    partial = False
    for name, run in result.runs.items():
        last = run.trials[-1]
        partial |= not last.status.ok
        cells = "".join(_cell(v, last) for v in last.rmse())
        paper = PAPER_TABLE.get(name)
        ptxt = "  ".join(f"{v:8.2f}" for v in paper) if paper else "       -         -         -"
        lines.append(f"{name:<22}{cells}  {_status(last):<20}{ptxt}")
    if partial:
        lines.append(PREFIX_NOTE)
    return "\n".join(line.rstrip() for line in lines)


def convergence_table(result: ExperimentResult) -> str:
    """Text table of the 3-D RMSE (m) of every trial."""
    n = result.trials
    head = f"{'3-D RMSE per trial (m)':<27}" + "".join(f"{j + 1:>11d} " for j in range(n))
    lines = [head, "-" * len(head)]
    partial = False
    for name, run in result.runs.items():
        partial |= any(not t.status.ok for t in run.trials)
        vals = "".join(_cell(t.rmse_3d(), t) for t in run.trials)
        lines.append(f"{name:<27}{vals}")
    if partial:
        lines.append(PREFIX_NOTE)
    return "\n".join(line.rstrip() for line in lines)
