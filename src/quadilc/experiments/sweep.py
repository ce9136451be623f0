"""Monte Carlo sweeps: many scenarios × controllers, on Dask, durable and resumable.

A sweep file (TOML) names a base scenario and the factors to vary::

    name = "smoke"
    base = "paper.toml"            # relative to the sweep file
    mode = "grid"                  # or "random" (then: samples = N, sample_seed = S)
    threshold = 0.01               # m, 3-D RMSE for "trials to threshold"
    [factors]
    controller = ["mpc", "mpc-ilc"]
    seed = [0, 1]                  # seeds the gust (and the noise, if the base has one)
    disturbance_scale = [1.0]      # multiplies the base disturbance
    gust_intensity = [0.0, 1.0]    # m/s, Dryden gust added to it
    mass_mismatch = [1.0, 1.2]     # controller model mass / true mass
    inertia_mismatch = [1.0]       # controller model inertia / true inertia
    motor_lag = [0.0, 0.03]        # s, the vehicle's motor time constant (the model has none)
    drag_scale = [1.0]             # x the vehicle's aerodynamics (rigid-body/RotorPy base only)
    trials = [5]
    [overrides.grid]               # deep-merged into the base scenario
    duration = 5.0

Every task is one controller flying one condition for ``trials`` trials. Its figures are
stored in ``DIR/tasks/<task_id>.json`` atomically as soon as it finishes; re-running the
same command skips stored tasks, so a killed sweep resumes with nothing lost or repeated.
``DIR/results.csv`` (one row per task, in task order) and ``DIR/summary.csv`` are rebuilt from
the store. Everything is seeded, so the rows equal those of an uninterrupted run.

A trial that diverged, crashed or was stopped is never a success: a task row gives the status
and horizon of its last trial and counts the trials that did not complete; "trials to
threshold" counts only completed trials; the RMSE statistics of ``summary.csv`` are over the
tasks whose last trial completed, and the prefix RMSE of the others is reported apart
(``prefix_rmse_mean``). The tables and figures quadilc writes are listed with their hashes in
``sweep.json``; one that changed since (a user's edit) is never overwritten.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import hashlib
import itertools
import json
import logging
import math
import os
import re
import secrets
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadilc._files import write_atomic
from quadilc.experiments.config import ConfigError, parse_config, read_toml
from quadilc.experiments.registry import CONTROLLERS
from quadilc.experiments.runner import run_experiment
from quadilc.report.store import FileRecord
from quadilc.sim.result import ExitKind

FACTORS = ("controller", "seed", "disturbance_scale", "gust_intensity", "mass_mismatch",
           "inertia_mismatch", "motor_lag", "drag_scale", "trials")
#: The factors that describe the vehicle and its model (a condition is all factors but the
#: seed and the controller).
_CONDITION = ("disturbance_scale", "gust_intensity", "mass_mismatch", "inertia_mismatch",
              "motor_lag", "drag_scale", "trials")
SWEEP_KEYS = {"name", "description", "base", "mode", "samples", "sample_seed", "threshold",
              "factors", "overrides"}
RESULT_COLUMNS = ("task_id", *FACTORS, "status_last", "horizon_last_s", "rmse_x", "rmse_y",
                  "rmse_z", "rmse_3d_first", "rmse_3d_last", "diverged_trials",
                  "stopped_trials", "trials_to_threshold")
SUMMARY_COLUMNS = ("controller", *_CONDITION, "tasks", "completed_tasks", "rmse_mean",
                   "rmse_std", "rmse_cvar10",
                   "prefix_rmse_mean", "diverged_fraction", "stopped_fraction",
                   "reached_fraction", "trials_to_threshold_mean")
#: Version of a task row's fields; part of the digest, so a store of older rows is refused
#: rather than summarized with missing columns.
ROW_FORMAT = 3
#: Default seconds to wait for a scheduler's answer, and with no worker in the cluster.
CONNECT_TIMEOUT = 10.0
WORKER_TIMEOUT = 60.0


class SweepError(ConfigError):
    """A sweep problem (bad file, unreachable scheduler, foreign or corrupt store)."""


@dataclass(frozen=True)
class Task:
    task_id: str
    controller: str
    seed: int
    disturbance_scale: float
    gust_intensity: float
    mass_mismatch: float
    inertia_mismatch: float
    motor_lag: float
    drag_scale: float
    trials: int


@dataclass(frozen=True)
class SweepSpec:
    name: str
    base: dict[str, Any]  # the base scenario document, overrides merged
    tasks: tuple[Task, ...]
    threshold: float
    digest: str  # identifies the sweep: a store made by another spec is refused


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _levels(factors: dict[str, Any], key: str, default: list[Any], kind: type) -> list[Any]:
    values = factors.get(key, default)
    if not isinstance(values, list) or not values:
        raise SweepError(f"factors.{key}: expected a non-empty list")
    for v in values:
        ok = isinstance(v, kind) and not isinstance(v, bool)
        if kind is float:
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not ok:
            raise SweepError(f"factors.{key}: expected {kind.__name__} values, got {v!r}")
    if len(set(values)) < len(values):
        # a level twice would fly the same tasks twice, as a controller named twice would
        raise SweepError(f"factors.{key}: a value is given twice ({values!r})")
    return values


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; every task's scenario is validated up front."""
    p = Path(path)
    raw = read_toml(p)
    for key in raw:
        if key not in SWEEP_KEYS:
            raise SweepError(f"{key}: unknown key; expected one of {', '.join(sorted(SWEEP_KEYS))}")
    base_name = raw.get("base")
    if not isinstance(base_name, str):
        raise SweepError("base: expected the path of a scenario file")
    base = read_toml((p.parent / base_name).resolve(), "base")
    overrides = raw.get("overrides", {})
    if not isinstance(overrides, dict):
        raise SweepError("overrides: expected a table")
    exp = overrides.get("experiment", {})
    for key in ("trials", "controllers", "seed") if isinstance(exp, dict) else ():
        if key in exp:
            factor = "controller" if key == "controllers" else key
            raise SweepError(f"overrides.experiment.{key}: set by the sweep's factors; "
                             f"give factors.{factor} instead")
    base = _merge(base, overrides)
    factors = raw.get("factors", {})
    if not isinstance(factors, dict):
        raise SweepError("factors: expected a table")
    for key in factors:
        if key not in FACTORS:
            raise SweepError(f"factors.{key}: unknown factor; expected one of {', '.join(FACTORS)}")
    levels = {
        "controller": _levels(factors, "controller", ["mpc-ilc"], str),
        "seed": _levels(factors, "seed", [0], int),
        "disturbance_scale": _levels(factors, "disturbance_scale", [1.0], float),
        "gust_intensity": _levels(factors, "gust_intensity", [0.0], float),
        "mass_mismatch": _levels(factors, "mass_mismatch", [1.0], float),
        "inertia_mismatch": _levels(factors, "inertia_mismatch", [1.0], float),
        "motor_lag": _levels(factors, "motor_lag", [_base_number(base, "motor_time_constant",
                                                               0.0)], float),
        "drag_scale": _levels(factors, "drag_scale", [_base_number(base, "drag_scale", 1.0)],
                              float),
        "trials": _levels(factors, "trials", [5], int),
    }
    for c in levels["controller"]:
        if c not in CONTROLLERS:
            raise SweepError(f"factors.controller: unknown controller {c!r}")
    for key in ("disturbance_scale", "gust_intensity", "motor_lag", "drag_scale"):
        if any(v < 0 for v in levels[key]):
            raise SweepError(f"factors.{key}: values must be >= 0")
    for key in ("mass_mismatch", "inertia_mismatch"):
        if any(v <= 0 for v in levels[key]):
            raise SweepError(f"factors.{key}: values must be > 0")
    if any(v < 1 for v in levels["trials"]):
        raise SweepError("factors.trials: values must be >= 1")
    if any(v < 0 for v in levels["seed"]):
        raise SweepError("factors.seed: values must be >= 0")
    combos = list(itertools.product(*(levels[f] for f in FACTORS)))
    mode = raw.get("mode", "grid")
    if mode == "random":
        n = raw.get("samples")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SweepError("samples: expected a positive integer in random mode")
        sample_seed = raw.get("sample_seed", 0)
        if not isinstance(sample_seed, int) or isinstance(sample_seed, bool) or sample_seed < 0:
            raise SweepError(f"sample_seed: expected a non-negative integer, got {sample_seed!r}")
        rng = np.random.default_rng(sample_seed)
        picks = rng.choice(len(combos), size=min(n, len(combos)), replace=False)
        combos = [combos[i] for i in sorted(picks)]
    elif mode != "grid":
        raise SweepError(f"mode: expected 'grid' or 'random', got {mode!r}")
    threshold = raw.get("threshold", 0.01)
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) \
            or not math.isfinite(threshold) or threshold <= 0:
        raise SweepError(f"threshold: expected a finite positive number (m), got {threshold!r}")
    tasks = []
    for i, c in enumerate(combos):
        fields = dict(zip(FACTORS, c, strict=True))
        task = Task(task_id=f"{i:05d}", **fields)
        try:
            task_config(base, task)
        except ConfigError as exc:
            raise SweepError(f"task {task.task_id}: {exc}") from None
        tasks.append(task)
    # the base scenario's content (overrides merged), every task and the threshold: a store
    # made by a sweep that differs in any of them is refused, never resumed into
    digest = hashlib.sha256(json.dumps([ROW_FORMAT, base, [asdict(t) for t in tasks],
                                        threshold], sort_keys=True).encode()).hexdigest()[:16]
    return SweepSpec(str(raw.get("name", p.stem)), base, tuple(tasks), float(threshold), digest)


def _base_number(base: dict[str, Any], key: str, default: float) -> float:
    """The base scenario's ``[vehicle] key``: a factor's level when the sweep does not vary it."""
    vehicle = base.get("vehicle")
    value = vehicle.get(key, default) if isinstance(vehicle, dict) else default
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SweepError(f"base: vehicle.{key}: expected a finite number, got {value!r}")
    return float(value)


def task_config(base: dict[str, Any], task: Task) -> Any:
    """The validated scenario of one task."""
    raw = copy.deepcopy(base)
    dist = raw.get("disturbance") or {"type": "zero"}
    parts: list[dict[str, Any]] = [{"type": "scaled", "factor": task.disturbance_scale,
                                    "part": dist}]
    if task.gust_intensity > 0:
        parts.append({"type": "dryden", "intensity": task.gust_intensity, "seed": task.seed})
    raw["disturbance"] = {"type": "sum", "parts": parts}
    if "noise" in raw:
        raw["noise"] = {**raw["noise"], "seed": 10_000 + task.seed}
    raw["model"] = {**raw.get("model", {}), "mass_scale": task.mass_mismatch,
                    "inertia_scale": task.inertia_mismatch}
    vehicle = {**raw.get("vehicle", {}), "motor_time_constant": task.motor_lag}
    # the paper plant has no aerodynamics to scale: its config refuses the key, and says so
    # when a sweep asks for drag on it
    if vehicle.get("plant", "paper") != "paper" or task.drag_scale != 1.0:
        vehicle["drag_scale"] = task.drag_scale
    raw["vehicle"] = vehicle
    # the factors replace these three; anything else the base's [experiment] holds is still
    # validated as the base's (a table that is not one is refused by parse_config)
    experiment = raw.get("experiment", {})
    raw["experiment"] = ({**experiment, "trials": task.trials, "controllers": [task.controller],
                          "seed": task.seed} if isinstance(experiment, dict) else experiment)
    return parse_config(raw, f"task-{task.task_id}")


def run_task(base: dict[str, Any], task: Task, threshold: float) -> dict[str, Any]:
    """Fly one task; its figures as a flat dict (one results.csv row).

    The RMSE figures are those of the last trial over its flown part; ``status_last`` says
    whether that is the whole trial. ``trials_to_threshold`` is the first trial that both
    completed and reached ``threshold`` (3-D RMSE, m), or "" if none did.
    """
    cfg = task_config(base, task)
    run = run_experiment(cfg).runs[task.controller]
    r3 = [t.rmse_3d() for t in run.trials]
    reached = [j + 1 for j, (t, v) in enumerate(zip(run.trials, r3, strict=True))
               if t.status.ok and v <= threshold]
    last_trial = run.trials[-1]
    last = last_trial.rmse()
    return {**asdict(task), "status_last": last_trial.status.kind.value,
            "horizon_last_s": float(last_trial.times[-1]),
            "rmse_x": float(last[0]), "rmse_y": float(last[1]),
            "rmse_z": float(last[2]), "rmse_3d_first": r3[0], "rmse_3d_last": r3[-1],
            "diverged_trials": sum(t.status.kind in (ExitKind.DIVERGED, ExitKind.CRASHED)
                                   for t in run.trials),
            "stopped_trials": sum(t.status.kind is ExitKind.STOPPED for t in run.trials),
            "trials_to_threshold": reached[0] if reached else ""}


# ---- the durable store

#: A temporary file of :func:`_atomic_write` (or a figure being saved): ``.NAME.PID-HEX.tmp``.
_TEMPORARY = re.compile(r"^\..+\.(\d+)-[0-9a-f]{8}\.tmp(\.png)?$")


def _clean_stale_temporaries(directory: Path) -> None:
    """Remove the temporary files a killed sweep left in ``directory`` (named by their pid)."""
    for f in directory.iterdir():
        m = _TEMPORARY.match(f.name)
        if m and f.is_file() and not f.is_symlink():
            try:
                os.kill(int(m.group(1)), 0)
            except ProcessLookupError:
                f.unlink(missing_ok=True)
            except (PermissionError, OSError):
                pass  # alive (another user's), or unknowable: leave it


class SweepStore:
    """``DIR/sweep.json`` (which sweep), ``DIR/tasks/<id>.json`` (one per finished task)."""

    def __init__(self, directory: str | Path, spec: SweepSpec):
        self.dir = Path(directory)
        self.spec = spec
        manifest = self.dir / "sweep.json"
        if self.dir.exists():
            if not self.dir.is_dir():
                raise SweepError(f"{directory}: exists and is not a directory")
            if manifest.exists():
                try:
                    info = json.loads(manifest.read_text())
                    digest = info["digest"]
                except (OSError, ValueError, KeyError, TypeError):
                    raise SweepError(f"{directory}: corrupt sweep store (sweep.json); "
                                     "refusing to touch it") from None
                if digest != spec.digest:
                    raise SweepError(f"{directory}: holds a different sweep ({digest}); "
                                     "refusing to overwrite it")
            elif any(self.dir.iterdir()):
                raise SweepError(f"{directory}: exists and does not hold a quadilc sweep; "
                                 "refusing to overwrite it")
        try:
            (self.dir / "tasks").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SweepError(f"--out {directory}: cannot create it: {exc.strerror or exc}") \
                from None
        for d in (self.dir, self.dir / "tasks"):
            _clean_stale_temporaries(d)
        self.files: dict[str, FileRecord] = {}  # tables and figures written, by name
        if manifest.exists():
            try:
                self.files = {k: FileRecord(int(v["size"]), str(v["sha256"]))
                              for k, v in json.loads(manifest.read_text())
                              .get("files", {}).items()}
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                raise SweepError(f"{directory}: corrupt sweep store (sweep.json); "
                                 "refusing to touch it") from None
        else:
            self._write_manifest()

    def _write_manifest(self) -> None:
        write_atomic(self.dir / "sweep.json", json.dumps(
            {"name": self.spec.name, "digest": self.spec.digest, "tasks": len(self.spec.tasks),
             "files": {k: asdict(v) for k, v in sorted(self.files.items())}}, indent=2))

    def _install(self, tmp: Path, name: str) -> Path:
        """Move the freshly written ``tmp`` to ``DIR/name``, never over a file quadilc did not
        write (or that changed since it did)."""
        path = self.dir / name
        try:
            self._check(name)
        except SweepError:
            tmp.unlink(missing_ok=True)
            raise
        self.files[name] = FileRecord.of(tmp)
        os.replace(tmp, path)
        return path

    def _check(self, name: str) -> None:
        """SweepError unless ``DIR/name`` is absent or as quadilc last wrote it."""
        path = self.dir / name
        if (path.exists() or path.is_symlink()) and (
                path.is_symlink() or not path.is_file()
                or FileRecord.of(path) != self.files.get(name)):
            raise SweepError(f"{path}: not as quadilc wrote it; refusing to overwrite it "
                             "(move it away and run again)")

    def check_outputs(self) -> None:
        """The tables and every file written before, checked before a task is flown: a
        table the user edited is refused now, not after the tasks."""
        for name in sorted({"results.csv", "summary.csv", *self.files}):
            self._check(name)

    def _write(self, name: str, text: str) -> Path:
        tmp = self.dir / f".{name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
        write_atomic(tmp, text)
        return self._install(tmp, name)

    def done(self) -> dict[str, dict[str, Any]]:
        """Stored results by task id; a damaged file is refused, not silently rerun."""
        out = {}
        ids = {t.task_id for t in self.spec.tasks}
        for f in sorted((self.dir / "tasks").glob("*.json")):
            try:
                row = json.loads(f.read_text())
                tid = row["task_id"]
            except (OSError, ValueError, KeyError, TypeError):
                raise SweepError(f"{f}: corrupt task result; remove it to rerun that task") \
                    from None
            if tid not in ids or f.stem != tid:
                raise SweepError(f"{f}: not a task of this sweep")
            out[tid] = row
        return out

    def save(self, row: dict[str, Any]) -> None:
        write_atomic(self.dir / "tasks" / f"{row['task_id']}.json", json.dumps(row))

    def write_tables(self) -> list[dict[str, Any]]:
        """Rebuild results.csv, summary.csv and the figures from the stored tasks."""
        done = self.done()
        rows = [done[t.task_id] for t in self.spec.tasks if t.task_id in done]
        try:
            self._write("results.csv", _csv(RESULT_COLUMNS, rows))
            self._write("summary.csv", _csv(SUMMARY_COLUMNS, summarize(rows)))
            plot_factors(rows, self.dir, install=self._install)
        finally:
            self._write_manifest()
        return rows


def _csv(columns: Iterable[str], rows: list[dict[str, Any]]) -> str:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore",
                       lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def cvar(values: np.ndarray, tail: float = 0.1) -> float:
    """Mean of the worst ``tail`` fraction (at least one value)."""
    v = np.sort(np.asarray(values, dtype=float))[::-1]
    return float(v[: max(1, int(math.ceil(tail * len(v))))].mean())


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per controller and condition (all factors but the seed): RMSE statistics.

    ``rmse_mean``/``rmse_std``/``rmse_cvar10`` are over the tasks whose last trial completed
    (``completed_tasks``; blank if none); ``prefix_rmse_mean`` is the mean RMSE of the others'
    flown part. ``diverged_fraction`` (diverged or crashed) and ``stopped_fraction`` are per
    trial; ``reached_fraction`` is per task, a trial counting only if it completed.
    """
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    keys = ("controller", *_CONDITION)
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, members in groups.items():
        ok = [m for m in members if m["status_last"] == ExitKind.COMPLETED.value]
        rm = np.array([m["rmse_3d_last"] for m in ok])
        prefix = [m["rmse_3d_last"] for m in members if m not in ok]
        reached = [m["trials_to_threshold"] for m in members if m["trials_to_threshold"] != ""]
        total_trials = sum(m["trials"] for m in members)
        out.append({**dict(zip(keys, key, strict=True)), "tasks": len(members),
                    "completed_tasks": len(ok),
                    "rmse_mean": float(rm.mean()) if ok else "",
                    "rmse_std": float(rm.std()) if ok else "",
                    "rmse_cvar10": cvar(rm) if ok else "",
                    "prefix_rmse_mean": float(np.mean(prefix)) if prefix else "",
                    "diverged_fraction": sum(m["diverged_trials"] for m in members)
                    / total_trials,
                    "stopped_fraction": sum(m["stopped_trials"] for m in members)
                    / total_trials,
                    "reached_fraction": len(reached) / len(members),
                    "trials_to_threshold_mean": float(np.mean(reached)) if reached else ""})
    return out


def plot_factors(rows: list[dict[str, Any]], out: Path,
                 install: Callable[[Path, str], Path] | None = None) -> list[Path]:
    """RMSE after the last trial against each swept factor, one line per controller.

    Only tasks whose last trial completed are drawn (a level with none is a gap).
    ``install(tmp, name)`` moves each figure into place (default: saved there directly).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    done = [r for r in rows if r["status_last"] == ExitKind.COMPLETED.value]
    for factor in ("seed", *_CONDITION):
        levels = sorted({r[factor] for r in rows})
        if len(levels) < 2:
            continue
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for c in sorted({r["controller"] for r in rows}):
            means = [np.mean([r["rmse_3d_last"] for r in done
                              if r["controller"] == c and r[factor] == lv] or [np.nan])
                     for lv in levels]
            ax.plot(levels, means, "o-", label=c)
        ax.set_xlabel(factor)
        ax.set_ylabel("3-D RMSE at the last trial (m)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"rmse_vs_{factor}.png"
        if install is None:
            path = out / name
            fig.savefig(path, dpi=90)
        else:
            tmp = out / f".{name}.{os.getpid()}-{secrets.token_hex(4)}.tmp.png"
            fig.savefig(tmp, dpi=90)
            path = install(tmp, name)
        plt.close(fig)
        paths.append(path)
    return paths


# ---- execution

def _probe(address: str, timeout: float) -> dict[str, Any]:
    """The identity of the Dask scheduler at ``address``, within ``timeout`` s or SweepError.

    ``Client(address, timeout=...)`` bounds only the TCP connect: a listener that accepts and
    then never speaks Dask (an HTTP server, say) would hang it. This asks the scheduler who it
    is over a raw comm, every step under a deadline, in a daemon thread that is abandoned if
    it still hangs.
    """
    import asyncio

    from distributed.comm import connect

    async def ask() -> Any:
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        try:
            await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
            return await asyncio.wait_for(comm.read(), timeout)
        finally:
            comm.abort()

    box: list[Any] = []

    def run() -> None:
        try:
            box.append(asyncio.run(ask()))
        except BaseException as exc:  # reported below, in the caller's thread
            box.append(exc)

    worker = threading.Thread(target=run, name="quadilc-probe", daemon=True)
    worker.start()
    worker.join(timeout + 2.0)
    reply = box[0] if box else TimeoutError()
    if isinstance(reply, BaseException):
        why = "no answer" if isinstance(reply, TimeoutError | asyncio.TimeoutError) else (
            str(reply).splitlines()[0] if str(reply) else type(reply).__name__)
        raise SweepError(f"--scheduler: cannot reach a Dask scheduler at {address} within "
                         f"{timeout:g} s ({why})")
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise SweepError(f"--scheduler: {address} answered, but not as a Dask scheduler")
    return reply


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored (in the main thread; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: Runs the embedded cluster in its own session (see :class:`_LocalCluster`).
_CLUSTER_SCRIPT = """
import sys
from dask.distributed import LocalCluster
if __name__ == "__main__":
    with LocalCluster(n_workers=int(sys.argv[1]), threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        print(cluster.scheduler_address, flush=True)
        sys.stdin.read()  # until the sweep closes the pipe, or dies
"""


class _LocalCluster:
    """A local Dask cluster in a process of its own session.

    A terminal sends Ctrl-C to its whole foreground process group; workers in it would each
    print a traceback. In a session of their own they never see it: this process decides,
    and stops them. The cluster also stops when this process dies (its stdin closes).
    """

    def __init__(self, n_workers: int, start_timeout: float = 120.0):
        import select
        import subprocess
        import sys
        import tempfile

        self._log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _CLUSTER_SCRIPT, str(n_workers)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=self._log, text=True, start_new_session=True)
        try:
            assert self.proc.stdout is not None
            ready, _, _ = select.select([self.proc.stdout], [], [], start_timeout)
            line = self.proc.stdout.readline().strip() if ready else ""
            if not line.startswith(("tcp://", "inproc://", "ws://", "tls://")):
                self._log.seek(0)
                last = [ln for ln in self._log.read().splitlines() if ln.strip()][-1:]
                raise SweepError("sweep: the local Dask cluster did not start"
                                 + (f" ({last[0].strip()})" if last else ""))
        except BaseException:
            self.close(fast=True)
            raise
        self.scheduler_address = line

    def close(self, fast: bool = False) -> None:
        """Stop the cluster: politely (close its stdin), or at once (``fast``)."""
        import subprocess

        if self.proc.poll() is None and not fast:
            try:
                if self.proc.stdin is not None:
                    self.proc.stdin.close()
                self.proc.wait(timeout=20)
            except (OSError, subprocess.TimeoutExpired):
                pass
        if self.proc.poll() is None or fast:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)  # the helper and its workers
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()


def _client(scheduler: str | None,  # type: ignore[no-untyped-def]
            connect_timeout: float = CONNECT_TIMEOUT):
    try:
        from dask.distributed import Client
    except ImportError:
        raise SweepError("sweep: needs Dask; pip install 'quadilc[sweep]'") from None
    if scheduler is None:
        cluster = _LocalCluster(min(2, os.cpu_count() or 1))
        try:
            return Client(cluster.scheduler_address, timeout=f"{connect_timeout}s"), cluster
        except BaseException:
            cluster.close(fast=True)
            raise
    # the scheduler answered run_sweep's probe before the store was made
    try:
        return Client(scheduler, timeout=f"{connect_timeout}s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler: cannot reach {scheduler}: {exc}") from None


@contextmanager
def _quiet_distributed() -> Iterator[None]:
    """Dask's loggers silenced (while a cluster is torn down after Ctrl-C or an error)."""
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _positive_seconds(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value <= 0:
        raise SweepError(f"{name}: expected a finite number of seconds > 0, got {value!r}")
    return float(value)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; the store holds every task finished before it."""

    def __init__(self, stored: int, total: int, directory: Path):
        super().__init__(f"{stored} of {total} tasks stored in {directory}; run the same "
                         "command again to resume")


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None,
              executor: str = "dask",
              on_done: Callable[[dict[str, Any]], None] | None = None,
              connect_timeout: float = CONNECT_TIMEOUT,
              worker_timeout: float = WORKER_TIMEOUT) -> list[dict[str, Any]]:
    """Run the tasks not yet stored in ``out``; returns all rows in task order.

    ``executor`` "dask" (default: an embedded local cluster, or ``scheduler``) or
    "sequential" (in this process, for debugging). A worker that dies mid-task has its task
    rescheduled by Dask; a task that raises is retried twice, then reported.

    ``connect_timeout`` (s) bounds the wait for ``scheduler`` to answer as a Dask scheduler;
    ``worker_timeout`` (s) bounds how long the cluster may have no worker at all while tasks
    are pending (SweepError then, with every finished task stored). On Ctrl-C the cluster is
    stopped quietly, the tables are rebuilt from what is stored, and
    :class:`SweepInterrupted` (a KeyboardInterrupt) says how much is.
    """
    connect_timeout = _positive_seconds("--connect-timeout", connect_timeout)
    worker_timeout = _positive_seconds("--worker-timeout", worker_timeout)
    if executor == "dask" and scheduler is not None:
        # before the store: nothing is made on disk for a sweep that cannot run
        try:
            _probe(scheduler, connect_timeout)
        except ImportError:
            raise SweepError("sweep: needs Dask; pip install 'quadilc[sweep]'") from None
    store = SweepStore(out, spec)
    store.check_outputs()
    pending = [t for t in spec.tasks if t.task_id not in store.done()]
    try:
        if pending and executor == "sequential":
            for t in pending:
                row = run_task(spec.base, t, spec.threshold)
                store.save(row)
                if on_done:
                    on_done(row)
        elif pending:
            _run_on_dask(spec, store, pending, scheduler, on_done, connect_timeout,
                         worker_timeout)
    except KeyboardInterrupt:
        with _sigint_ignored():  # a second Ctrl-C must not leave the tables half rebuilt
            rows = store.write_tables()
        raise SweepInterrupted(len(rows), len(spec.tasks), store.dir) from None
    except BaseException:
        with contextlib.suppress(Exception):  # the tables agree with the store, as far as it got
            store.write_tables()
        raise
    return store.write_tables()


def _run_on_dask(spec: SweepSpec, store: SweepStore, pending: list[Task],
                 scheduler: str | None, on_done: Callable[[dict[str, Any]], None] | None,
                 connect_timeout: float, worker_timeout: float) -> None:
    from dask.distributed import wait

    client, cluster = _client(scheduler, connect_timeout)
    try:
        futures = {client.submit(run_task, spec.base, t, spec.threshold, pure=False,
                                 retries=2, key=f"quadilc-{spec.digest}-{t.task_id}")
                   for t in pending}
        idle_since: float | None = None
        poll = min(1.0, worker_timeout / 4)
        while futures:
            try:
                done = wait(list(futures), timeout=poll, return_when="FIRST_COMPLETED").done
            except TimeoutError:
                done = set()
            for fut in sorted(done, key=lambda f: str(f.key)):
                futures.discard(fut)
                row = fut.result()
                store.save(row)
                if on_done:
                    on_done(row)
            if done:
                idle_since = None
                continue
            if client.nthreads():
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > worker_timeout:
                where = scheduler or "the local cluster"
                raise SweepError(f"sweep: {where} has had no worker for {worker_timeout:g} s "
                                 f"with {len(futures)} tasks pending; the finished ones are "
                                 f"stored in {store.dir} (start workers and run again, or "
                                 "raise --worker-timeout)")
    except BaseException:
        with _quiet_distributed():
            client.close(timeout=5)
            if cluster is not None:
                cluster.close(fast=True)
        raise
    with _quiet_distributed():
        client.close()
        if cluster is not None:
            cluster.close()
