"""Results on disk, written atomically: the directory appears complete or not at all.

Layout of DIR: ``rmse.csv`` (controller, iteration, rmse_x, rmse_y, rmse_z; iteration 1 is
the first trial), ``summary.json`` (resolved config, versions, seeds, git commit, exit status
of every trial), ``logs/<controller>.npz`` (per trial ``trialJ_times`` (K+1,),
``trialJ_states`` (K+1, 12), ``trialJ_reference`` (K+1, 3), ``trialJ_inputs`` (K, 4),
``trialJ_disturbances`` (K, 6); SI units) and the PNG plots.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadilc import __version__
from quadilc.experiments.runner import ExperimentResult


class ResultsDirError(ValueError):
    pass


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _versions() -> dict[str, str]:
    import matplotlib
    import numba
    import scipy

    return {"quadilc": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "matplotlib": matplotlib.__version__}


def summary(result: ExperimentResult, wall_time: float) -> dict[str, Any]:
    cfg = result.config
    return {
        "name": cfg.name, "config": cfg.raw, "trials": cfg.trials, "seed": cfg.seed,
        "versions": _versions(), "git_commit": _git_commit(), "wall_time_s": wall_time,
        "controllers": {
            name: {"wall_time_s": run.wall_time,
                   "trials": [{"iteration": t.trial + 1, "status": t.status.kind.value,
                               "status_time": t.status.time, "reason": t.status.reason,
                               "rmse": t.rmse().tolist(), "rmse_3d": t.rmse_3d(),
                               "max_error": t.max_error(),
                               "qp_failures": t.diagnostics.qp_failures,
                               "saturated_steps": t.diagnostics.saturated_steps,
                               "rolled_back": t.diagnostics.rolled_back,
                               "learning_gain": t.diagnostics.learning_gain,
                               "horizon_s": float(t.times[-1]),
                               "repeating_error": t.diagnostics.repeating_error,
                               "constraint_activity": t.diagnostics.constraint_activity}
                              for t in run.trials]}
            for name, run in result.runs.items()},
    }


def write_results(result: ExperimentResult, out: str | Path, wall_time: float,
                  extra: Callable[[Path], object] | None = None) -> Path:
    """Write everything into ``out`` atomically; ``extra(tmpdir)`` may add files (plots)."""
    dest = Path(out).resolve()
    if dest.exists() and (not dest.is_dir() or (any(dest.iterdir())
                                                and not (dest / "summary.json").exists())):
        raise ResultsDirError(f"{out}: exists and does not hold quadilc results; refusing "
                              "to overwrite it")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.partial-", dir=dest.parent))
    try:
        with open(tmp / "rmse.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", "iteration", "rmse_x", "rmse_y", "rmse_z"])
            for name, run in result.runs.items():
                for t in run.trials:
                    w.writerow([name, t.trial + 1, *(f"{v:.6g}" for v in t.rmse())])
        (tmp / "summary.json").write_text(json.dumps(summary(result, wall_time), indent=2))
        (tmp / "logs").mkdir()
        for name, run in result.runs.items():
            arrays: dict[str, np.ndarray] = {}
            for t in run.trials:
                j = t.trial
                arrays[f"trial{j}_times"] = t.times
                arrays[f"trial{j}_states"] = t.states
                arrays[f"trial{j}_reference"] = t.reference
                arrays[f"trial{j}_inputs"] = t.inputs
                arrays[f"trial{j}_disturbances"] = t.disturbances
            np.savez_compressed(tmp / "logs" / f"{name}.npz", **arrays)  # type: ignore[arg-type]
        if extra is not None:
            extra(tmp)
        old = None
        if dest.exists():
            old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
            dest.rename(old)
        tmp.rename(dest)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest


def load_results(directory: str | Path) -> ExperimentResult:
    """Rebuild an experiment's logs from a results directory (for redrawing plots)."""
    from quadilc.control.base import ControlDiagnostics
    from quadilc.experiments.config import parse_config
    from quadilc.experiments.runner import ControllerRun
    from quadilc.sim.result import ExitKind, ExitStatus, TrialResult

    d = Path(directory)
    if not (d / "summary.json").is_file():
        raise ResultsDirError(f"{directory}: no summary.json; not a quadilc results directory")
    try:
        summ = json.loads((d / "summary.json").read_text())
        cfg = parse_config(summ["config"], summ.get("name", "scenario"))
        result = ExperimentResult(cfg)
        for name, info in summ["controllers"].items():
            logs = np.load(d / "logs" / f"{name}.npz")
            trials = []
            for j, t in enumerate(info["trials"]):
                states = logs[f"trial{j}_states"]
                status = ExitStatus(ExitKind(t["status"]), t["status_time"], t["reason"])
                diag = ControlDiagnostics(
                    qp_failures=t["qp_failures"], saturated_steps=t["saturated_steps"],
                    rolled_back=t["rolled_back"], learning_gain=t["learning_gain"],
                    repeating_error=t.get("repeating_error"),
                    constraint_activity=t.get("constraint_activity"))
                trials.append(TrialResult(
                    times=logs[f"trial{j}_times"], states=states,
                    reference=logs[f"trial{j}_reference"],
                    reference_yaw=np.zeros(len(states)), inputs=logs[f"trial{j}_inputs"],
                    applied_inputs=logs[f"trial{j}_inputs"],
                    disturbances=logs[f"trial{j}_disturbances"], status=status, trial=j,
                    diagnostics=diag))
            result.runs[name] = ControllerRun(name, trials, info["wall_time_s"])
    except (KeyError, OSError, ValueError) as exc:
        raise ResultsDirError(f"{directory}: corrupt results ({exc})") from None
    return result
