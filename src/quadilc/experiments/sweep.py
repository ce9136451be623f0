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
    trials = [5]
    [overrides.grid]               # deep-merged into the base scenario
    duration = 5.0

Every task is one controller flying one condition for ``trials`` trials. Its figures are
stored in ``DIR/tasks/<task_id>.json`` atomically as soon as it finishes; re-running the
same command skips stored tasks, so a killed sweep resumes with nothing lost or repeated.
``DIR/results.csv`` (one row per task, in task order) and ``DIR/summary.csv`` are rebuilt from
the store. Everything is seeded, so the rows equal those of an uninterrupted run.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadilc.experiments.config import ConfigError, parse_config, read_toml
from quadilc.experiments.registry import CONTROLLERS
from quadilc.experiments.runner import run_experiment

FACTORS = ("controller", "seed", "disturbance_scale", "gust_intensity", "mass_mismatch",
           "trials")
SWEEP_KEYS = {"name", "description", "base", "mode", "samples", "sample_seed", "threshold",
              "factors", "overrides"}
RESULT_COLUMNS = ("task_id", *FACTORS, "rmse_x", "rmse_y", "rmse_z", "rmse_3d_first",
                  "rmse_3d_last", "diverged_trials", "trials_to_threshold")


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
        "trials": _levels(factors, "trials", [5], int),
    }
    for c in levels["controller"]:
        if c not in CONTROLLERS:
            raise SweepError(f"factors.controller: unknown controller {c!r}")
    for key, lo in (("disturbance_scale", 0.0), ("gust_intensity", 0.0)):
        if any(v < lo for v in levels[key]):
            raise SweepError(f"factors.{key}: values must be >= {lo}")
    if any(v <= 0 for v in levels["mass_mismatch"]):
        raise SweepError("factors.mass_mismatch: values must be > 0")
    if any(v < 1 for v in levels["trials"]) or any(v < 0 for v in levels["seed"]):
        raise SweepError("factors.trials: values must be >= 1; factors.seed: >= 0")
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
    digest = hashlib.sha256(json.dumps([base, [asdict(t) for t in tasks], threshold],
                                       sort_keys=True).encode()).hexdigest()[:16]
    return SweepSpec(str(raw.get("name", p.stem)), base, tuple(tasks), float(threshold), digest)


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
    raw["model"] = {**raw.get("model", {}), "mass_scale": task.mass_mismatch}
    raw["experiment"] = {"trials": task.trials, "controllers": [task.controller],
                         "seed": task.seed}
    return parse_config(raw, f"task-{task.task_id}")


def run_task(base: dict[str, Any], task: Task, threshold: float) -> dict[str, Any]:
    """Fly one task; its figures as a flat dict (one results.csv row)."""
    cfg = task_config(base, task)
    run = run_experiment(cfg).runs[task.controller]
    r3 = [t.rmse_3d() for t in run.trials]
    reached = [j + 1 for j, v in enumerate(r3) if v <= threshold]
    last = run.trials[-1].rmse()
    return {**asdict(task), "rmse_x": float(last[0]), "rmse_y": float(last[1]),
            "rmse_z": float(last[2]), "rmse_3d_first": r3[0], "rmse_3d_last": r3[-1],
            "diverged_trials": sum(not t.status.ok for t in run.trials),
            "trials_to_threshold": reached[0] if reached else ""}


# ---- the durable store

def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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
        (self.dir / "tasks").mkdir(parents=True, exist_ok=True)
        if not manifest.exists():
            _atomic_write(manifest, json.dumps({"name": spec.name, "digest": spec.digest,
                                                "tasks": len(spec.tasks)}, indent=2))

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
        _atomic_write(self.dir / "tasks" / f"{row['task_id']}.json", json.dumps(row))

    def write_tables(self) -> list[dict[str, Any]]:
        """Rebuild results.csv and summary.csv (atomically) from the stored tasks."""
        done = self.done()
        rows = [done[t.task_id] for t in self.spec.tasks if t.task_id in done]
        _atomic_write(self.dir / "results.csv", _csv(RESULT_COLUMNS, rows))
        summ = summarize(rows)
        cols = ("controller", "disturbance_scale", "gust_intensity", "mass_mismatch", "trials",
                "tasks", "rmse_mean", "rmse_std", "rmse_cvar10", "diverged_fraction",
                "reached_fraction", "trials_to_threshold_mean")
        _atomic_write(self.dir / "summary.csv", _csv(cols, summ))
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
    """Per controller and condition (all factors but the seed): RMSE statistics."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    keys = ("controller", "disturbance_scale", "gust_intensity", "mass_mismatch", "trials")
    for r in rows:
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out = []
    for key, members in groups.items():
        rm = np.array([m["rmse_3d_last"] for m in members])
        reached = [m["trials_to_threshold"] for m in members if m["trials_to_threshold"] != ""]
        total_trials = sum(m["trials"] for m in members)
        out.append({**dict(zip(keys, key, strict=True)), "tasks": len(members),
                    "rmse_mean": float(rm.mean()), "rmse_std": float(rm.std()),
                    "rmse_cvar10": cvar(rm),
                    "diverged_fraction": sum(m["diverged_trials"] for m in members)
                    / total_trials,
                    "reached_fraction": len(reached) / len(members),
                    "trials_to_threshold_mean": float(np.mean(reached)) if reached else ""})
    return out


def plot_factors(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """RMSE after the last trial against each swept factor, one line per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for factor in ("seed", "disturbance_scale", "gust_intensity", "mass_mismatch", "trials"):
        levels = sorted({r[factor] for r in rows})
        if len(levels) < 2:
            continue
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for c in sorted({r["controller"] for r in rows}):
            means = [np.mean([r["rmse_3d_last"] for r in rows
                              if r["controller"] == c and r[factor] == lv] or [np.nan])
                     for lv in levels]
            ax.plot(levels, means, "o-", label=c)
        ax.set_xlabel(factor)
        ax.set_ylabel("3-D RMSE at the last trial (m)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"rmse_vs_{factor}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


# ---- execution

def _client(scheduler: str | None):  # type: ignore[no-untyped-def]
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("sweep: needs Dask; pip install 'quadilc[sweep]'") from None
    if scheduler is None:
        cluster = LocalCluster(n_workers=min(2, os.cpu_count() or 1), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        return Client(cluster), cluster
    try:
        return Client(scheduler, timeout="5s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler: cannot reach {scheduler}: {exc}") from None


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None,
              executor: str = "dask",
              on_done: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run the tasks not yet stored in ``out``; returns all rows in task order.

    ``executor`` "dask" (default: an embedded local cluster, or ``scheduler``) or
    "sequential" (in this process, for debugging). A worker that dies mid-task has its task
    rescheduled by Dask; a task that raises is retried twice, then reported.
    """
    store = SweepStore(out, spec)
    pending = [t for t in spec.tasks if t.task_id not in store.done()]
    if pending and executor == "sequential":
        for t in pending:
            row = run_task(spec.base, t, spec.threshold)
            store.save(row)
            if on_done:
                on_done(row)
    elif pending:
        from dask.distributed import as_completed

        client, cluster = _client(scheduler)
        try:
            futures = [client.submit(run_task, spec.base, t, spec.threshold, pure=False,
                                     retries=2, key=f"quadilc-{spec.digest}-{t.task_id}")
                       for t in pending]
            for fut in as_completed(futures):
                row = fut.result()
                store.save(row)
                if on_done:
                    on_done(row)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    rows = store.write_tables()
    plot_factors(rows, store.dir)
    return rows
