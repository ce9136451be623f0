"""Tables of an experiment: the paper-style RMSE table and the per-trial convergence.

A trial that did not complete (diverged, crashed, or stopped by the safety bound) is never
shown as a plain figure: its RMSE covers only the flown part, so it is printed in parentheses
with the status beside it, and a note says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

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


def _paper_gains(raw: dict[str, Any]) -> list[float] | None:
    """The gains of the paper's D in a scenario document (None if it flies another one)."""
    dist = raw.get("disturbance", {})
    parts = dist.get("parts", [dist]) if dist.get("type") == "sum" else [dist]
    for part in parts:
        if part.get("type") == "paper":
            return [float(g) for g in part.get("gains", [1.0] * 6)]
    return None


def setting(raw: dict[str, Any]) -> str:
    """One line saying how a run's setting compares with the paper's (for the tables).

    The paper's figures come from its own setting, D = 10 + 20 sin(2πt) at gain 1 on every
    channel with rotors that are unbounded and may push, which no vehicle can fly
    (docs/paper-fidelity.md); a run in another setting says by how much its D is scaled.
    """
    gains = _paper_gains(raw)
    literal = raw.get("vehicle", {}).get("preset") == "paper-literal"
    if gains is not None and literal and all(g == 1.0 for g in gains):
        return ("setting: the paper's own, D = 10 + 20 sin(2 pi t) at gain 1 on all six "
                "channels, rotors unbounded and able to push: physically unrealizable "
                "(peaks below); paper columns: the paper's figures in this same setting")
    where = "rotors bounded" if not literal else "rotors unbounded"
    if gains is None:
        d = "no paper disturbance"
    else:
        d = ("the paper's D scaled per channel by [" + ", ".join(f"{g:g}" for g in gains)
             + "] (x y z forces, roll pitch yaw torques)")
    return (f"setting: {d}, {where}; paper columns: the paper's own figures, in its literal "
            "setting (D at gain 1, unbounded rotors), not this one")


def peaks_table(runs: Mapping[str, Any]) -> str:
    """Per controller (``runs``: name → a run with ``.trials``), over every trial flown: peak
    tilt (deg), thrust range (N, with the sign the paper's model allows) and peak moments
    |u2|, |u3| (N), |u4| (N·m)."""
    head = (f"{'peaks over all trials':<22}{'tilt deg':>10}{'thrust min N':>14}"
            f"{'thrust max N':>14}{'|u2| N':>10}{'|u3| N':>10}{'|u4| Nm':>10}")
    lines = [head, "-" * len(head)]
    for name, run in runs.items():
        states = np.concatenate([t.states for t in run.trials])
        inputs = np.concatenate([t.applied_inputs for t in run.trials])
        tilt = np.degrees(np.max(np.abs(states[:, 3:5]))) if states.size else float("nan")
        if inputs.size:
            lo, hi = float(inputs[:, 0].min()), float(inputs[:, 0].max())
            m = np.max(np.abs(inputs[:, 1:]), axis=0)
        else:
            lo = hi = float("nan")
            m = np.full(3, np.nan)
        lines.append(f"{name:<22}{tilt:10.1f}{lo:14.2f}{hi:14.2f}{m[0]:10.2f}{m[1]:10.2f}"
                     f"{m[2]:10.3f}" + ("  thrust < 0" if lo < 0 else ""))
    return "\n".join(lines)


def rmse_table(result: ExperimentResult) -> str:
    """Text table of the RMSE at the last trial beside the paper's figures, with a line
    saying how this run's setting compares with the paper's (:func:`setting`)."""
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
    lines.append(setting(result.raw_config))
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
