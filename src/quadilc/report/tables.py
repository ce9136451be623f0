"""Tables of an experiment: the paper-style RMSE table and the per-trial convergence."""

from __future__ import annotations

from quadilc.experiments.runner import ExperimentResult

#: The paper's RMSE after five iterations (m).
PAPER_TABLE = {"mpc-ilc": (0.05, 0.04, 0.02), "smc-ilc": (0.12, 0.10, 0.08),
               "robust-ilc": (0.15, 0.13, 0.10)}


def rmse_table(result: ExperimentResult) -> str:
    """Text table of the RMSE at the last trial beside the paper's figures."""
    n = result.config.trials
    lines = [f"RMSE at trial {n} (m)          x        y        z     status      "
             f"paper x   paper y   paper z",
             "-" * 92]
    for name, run in result.runs.items():
        last = run.trials[-1]
        x, y, z = last.rmse()
        paper = PAPER_TABLE.get(name)
        ptxt = "  ".join(f"{v:8.2f}" for v in paper) if paper else "       -         -         -"
        lines.append(f"{name:<26}{x:9.4f}{y:9.4f}{z:9.4f}   {last.status.kind.value:<10}  {ptxt}")
    return "\n".join(lines)


def convergence_table(result: ExperimentResult) -> str:
    """Text table of the 3-D RMSE (m) of every trial."""
    n = result.config.trials
    head = "3-D RMSE per trial (m)     " + "".join(f"{j + 1:>9d}" for j in range(n))
    lines = [head, "-" * len(head)]
    for name, run in result.runs.items():
        vals = "".join(f"{t.rmse_3d():9.4f}" for t in run.trials)
        lines.append(f"{name:<27}{vals}")
    return "\n".join(lines)
