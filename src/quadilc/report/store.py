"""Results on disk: written whole, listed in a manifest, never over anything quadilc did not write.

Layout of DIR (docs/results-and-files.md):

- ``rmse.csv``: controller, iteration (1 = the first trial), rmse_x, rmse_y, rmse_z (m, over
  the flown part), status (``completed``, ``diverged``, ``crashed``, ``stopped``), horizon_s
  (s flown);
- ``summary.json``: the scenario document, versions, seed, git commit, per trial its status,
  figures and diagnostics;
- ``logs/<controller>.npz``: per trial J ``trialJ_times`` (K+1,), ``trialJ_states`` (K+1, 12),
  ``trialJ_reference`` (K+1, 3), ``trialJ_reference_yaw`` (K+1,), ``trialJ_inputs`` (K, 4)
  commanded, ``trialJ_applied_inputs`` (K, 4), ``trialJ_disturbances`` (K, 6),
  ``trialJ_measurements`` (K, 12) what the controller received, ``trialJ_rotor_states``
  (K+1, 4) and ``trialJ_plant_states`` (K+1, P) the plant's own state; SI units;
- the figures (PNG) and, after ``quadilc report``, ``report.html``;
- ``manifest.json``: every file above with its size and SHA-256.

Ownership: quadilc writes into DIR only when DIR does not exist, is empty, or holds nothing but
the files its manifest lists, each unchanged. Anything else (a user's file, a ``summary.json``
quadilc did not write, an edited figure) makes it refuse, with one line, before the flight.
New results are staged in a marked hidden directory (``.quadilc-partial-<pid>-<token>``,
holding ``.quadilc-partial`` with the writer's pid and host) and moved into place; staging
directories whose writer is no longer running are removed the next time.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import json
import os
import platform
import secrets
import shutil
import socket
import subprocess
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from quadilc import __version__
from quadilc._files import write_atomic
from quadilc.results import ControllerRun, ExperimentResult

MANIFEST = "manifest.json"
FORMAT = "quadilc-results"
FORMAT_VERSION = 1
MARKER = ".quadilc-partial"  # inside a staging directory: who is writing it
STAGING = ".quadilc-partial-"  # prefix of a staging directory inside DIR
RMSE_COLUMNS = ("controller", "iteration", "rmse_x", "rmse_y", "rmse_z", "status", "horizon_s")


class ResultsDirError(ValueError):
    """A results directory that cannot be written or read; the message is one line."""


# ---- manifest and ownership

@dataclasses.dataclass(frozen=True)
class FileRecord:
    """What quadilc wrote at one path: size, bytes, and SHA-256 (hex)."""

    size: int
    sha256: str

    @classmethod
    def of(cls, path: Path) -> FileRecord:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        return cls(path.stat().st_size, h.hexdigest())


@dataclasses.dataclass(frozen=True)
class Manifest:
    """The files quadilc wrote in a results directory (paths relative to it, POSIX style).

    ``files`` maps a path to the records accepted there: one, except while a directory is
    being updated in place (``complete`` False), when both the old and the new file are.
    """

    files: dict[str, tuple[FileRecord, ...]]
    complete: bool = True

    def to_json(self) -> str:
        return json.dumps({"format": FORMAT, "version": FORMAT_VERSION,
                           "written_by": f"quadilc {__version__}", "complete": self.complete,
                           "files": {p: [dataclasses.asdict(r) for r in recs]
                                     for p, recs in sorted(self.files.items())}}, indent=1)

    @classmethod
    def read(cls, directory: Path) -> Manifest | None:
        """The manifest of ``directory``; None when there is none or it is not quadilc's."""
        path = directory / MANIFEST
        if not path.is_file() or path.is_symlink():
            return None
        try:
            doc = json.loads(path.read_text())
            if doc.get("format") != FORMAT:
                return None
            files = {str(p): tuple(FileRecord(int(r["size"]), str(r["sha256"])) for r in recs)
                     for p, recs in doc["files"].items()}
            return cls(files, bool(doc.get("complete", True)))
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None

    def accepts(self, rel: str, path: Path) -> bool:
        recs = self.files.get(rel)
        if not recs:
            return False
        size = path.stat().st_size
        if all(r.size != size for r in recs):
            return False
        return FileRecord.of(path) in recs


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def _staging_owner(path: Path) -> tuple[int, bool] | None:
    """(pid, alive) of the quadilc process writing staging directory ``path``; None if ``path``
    is not a quadilc staging directory (no readable marker). A writer on another host counts
    as alive: its liveness cannot be known from here."""
    marker = path / MARKER
    if path.is_symlink() or not path.is_dir() or not marker.is_file():
        return None
    try:
        info = json.loads(marker.read_text())
        pid, host = int(info["pid"]), str(info["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return pid, (host != socket.gethostname() or _pid_alive(pid))


def _clean_stale(parent: Path, prefix: str) -> None:
    """Remove ``parent``'s staging directories named ``prefix*`` whose writer is gone."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        if entry.name.startswith(prefix):
            owner = _staging_owner(entry)
            if owner is not None and not owner[1]:
                shutil.rmtree(entry, ignore_errors=True)


def _walk(directory: Path) -> Iterator[tuple[str, Path]]:
    """Every entry under ``directory`` (relative POSIX path, path), not following links,
    skipping the inside of staging directories."""
    for root, dirs, files in os.walk(directory):
        base = Path(root)
        for name in sorted(files):
            yield (base / name).relative_to(directory).as_posix(), base / name
        keep = []
        for name in sorted(dirs):
            rel = (base / name).relative_to(directory).as_posix()
            yield rel, base / name
            if not (base == directory and name.startswith(STAGING)) and \
                    not (base / name).is_symlink():
                keep.append(name)
        dirs[:] = keep


def ownership_problem(directory: Path, manifest: Manifest | None) -> str:
    """Why quadilc may not replace the contents of ``directory`` ("" if it may)."""
    listed_dirs = {p for rel in (manifest.files if manifest else {})
                   for p in Path(rel).parents if p != Path(".")}
    listed_dirs_s = {p.as_posix() for p in listed_dirs}
    for rel, path in _walk(directory):
        if rel == MANIFEST and manifest is not None:
            continue
        if path.is_symlink():
            return f"holds {rel}, a link quadilc did not make"
        if path.is_dir():
            if "/" not in rel and rel.startswith(STAGING):
                owner = _staging_owner(path)
                if owner is None:
                    return f"holds {rel}, which quadilc did not write"
                if owner[0] == os.getpid():
                    continue  # this process's own staging
                if owner[1]:
                    return f"another quadilc (pid {owner[0]}) is writing into it"
                continue  # stale, ours: cleaned before writing
            if rel in listed_dirs_s:
                continue
            return f"holds {rel}/, which quadilc did not write"
        if rel == MARKER and manifest is not None:
            continue  # left by a writer stopped between its last two steps
        if manifest is None or rel not in manifest.files:
            return f"holds {rel}, which quadilc did not write"
        if not manifest.accepts(rel, path):
            return f"{rel} changed since quadilc wrote it"
    return ""


def _is_empty(directory: Path) -> bool:
    return not any(directory.iterdir())


# ---- staging and committing

class Reservation:
    """A results directory checked and a staging directory made, before anything is flown.

    ``reserve(out)`` does every check a later write needs (``out`` is a directory or can be
    created, holds nothing foreign, a staging directory can be made and written); then
    :meth:`write` stages the results and moves them into place, or :meth:`release` removes
    the staging directory (and any parent it had to create). Use as a context manager.
    """

    def __init__(self, out: str | Path):
        self.out = str(out)
        self.dest = Path(out).absolute()
        self._created: list[Path] = []  # parents of dest made here, outermost first
        self.staging = self._make_staging()

    def _fail(self, why: str) -> ResultsDirError:
        return ResultsDirError(f"--out {self.out}: {why}")

    def _make_staging(self) -> Path:
        dest = self.dest
        if dest.is_symlink() and not dest.exists():
            raise self._fail("is a dangling link")
        if dest.exists():
            if not dest.is_dir():
                raise self._fail("exists and is not a directory")
            why = ownership_problem(dest, Manifest.read(dest))
            if why:
                raise self._fail(f"{why}; refusing to write into it (choose another --out)")
            _clean_stale(dest, STAGING)
            where, prefix = dest, STAGING
        else:
            ancestor = dest.parent
            missing = []
            while not ancestor.exists():
                missing.append(ancestor)
                ancestor = ancestor.parent
            if not ancestor.is_dir():
                raise self._fail(f"{ancestor} is not a directory")
            for d in reversed(missing):
                try:
                    d.mkdir()
                except OSError as exc:
                    self.release()
                    raise self._fail(f"cannot create {d}: {exc.strerror or exc}") from None
                self._created.append(d)
            _clean_stale(dest.parent, f".{dest.name}{STAGING}")
            where, prefix = dest.parent, f".{dest.name}{STAGING}"
        staging = where / f"{prefix}{os.getpid()}-{secrets.token_hex(4)}"
        try:
            staging.mkdir()  # mode 0777 minus the umask, like any directory the user makes
            (staging / MARKER).write_text(json.dumps({
                "pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}))
        except OSError as exc:
            shutil.rmtree(staging, ignore_errors=True)
            self.release()
            raise self._fail(f"cannot write there: {exc.strerror or exc}") from None
        return staging

    def __enter__(self) -> Reservation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        """Remove the staging directory and the parents made for it (if still empty)."""
        staging = getattr(self, "staging", None)
        if staging is not None and staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
        for d in reversed(self._created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty
        self._created = []

    def write(self, result: ExperimentResult, wall_time: float,
              extra: Callable[[Path], object] | None = None) -> Path:
        """Stage ``result`` (and what ``extra(dir)`` adds, e.g. plots) and move it into place.

        The directory is re-checked just before the move: a file a user put there during the
        flight is never touched (the write is refused instead).
        """
        _stage_results(self.staging, result, wall_time)
        if extra is not None:
            extra(self.staging)
        commit(self.staging, self.dest, replace=True, label=f"--out {self.out}")
        self._created = []  # they now hold the results
        return self.dest


def reserve(out: str | Path) -> Reservation:
    """Check ``out`` and make its staging directory (before flying); see :class:`Reservation`."""
    return Reservation(out)


def _staged_files(staging: Path) -> dict[str, FileRecord]:
    files = {}
    for rel, path in _walk(staging):
        if path.is_file() and rel not in (MARKER, MANIFEST):
            files[rel] = FileRecord.of(path)
    return files


def commit(staging: Path, dest: Path, replace: bool, label: str) -> None:
    """Move every file staged in ``staging`` into ``dest`` and list it in the manifest.

    ``replace``: the staged files are the whole new content (quadilc's old files not among
    them are removed); otherwise they are added to (or replace their namesakes in) the
    existing results. Only files the manifest lists, unchanged, are ever replaced or removed.
    """
    new = _staged_files(staging)
    if not dest.exists():
        # a fresh directory appears complete or not at all: one rename
        write_atomic(staging / MANIFEST, Manifest({p: (r,) for p, r in new.items()}).to_json())
        try:
            staging.rename(dest)
        except OSError:
            if not dest.is_dir():
                raise
            # made by someone meanwhile: fall through to the in-place update
        else:
            (dest / MARKER).unlink(missing_ok=True)
            return
    old = Manifest.read(dest)
    if replace:
        why = ownership_problem(dest, old)
    else:
        if old is None or not old.complete:
            raise ResultsDirError(f"{label}: no complete quadilc manifest; refusing to write "
                                  "into it")
        why = ""
        for rel in sorted(new):
            target = dest / rel
            if (target.exists() or target.is_symlink()) and not (
                    target.is_file() and not target.is_symlink() and old.accepts(rel, target)):
                why = (f"{rel} changed since quadilc wrote it" if rel in old.files
                       else f"holds {rel}, which quadilc did not write")
                break
    if why:
        raise ResultsDirError(f"{label}: {why}; refusing to write into it")
    old_files = dict(old.files) if old is not None else {}
    # 1. a transitional manifest accepting old and new: whatever instant this stops at, every
    #    file present is listed (the directory stays quadilc's), and it reads as incomplete
    union = {p: tuple(dict.fromkeys((*old_files.get(p, ()), *((new[p],) if p in new else ()))))
             for p in set(old_files) | set(new)}
    write_atomic(dest / MANIFEST, Manifest(union, complete=False).to_json())
    # 2. the new files, one rename each
    for rel in sorted(new):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / rel, target)
    # 3. quadilc's old files that are not part of the new results (checked unchanged above)
    final: dict[str, tuple[FileRecord, ...]] = {p: (r,) for p, r in new.items()}
    if replace:
        for rel in sorted(set(old_files) - set(new)):
            (dest / rel).unlink(missing_ok=True)
            for parent in Path(rel).parents:
                if parent != Path("."):
                    with contextlib.suppress(OSError):
                        (dest / parent).rmdir()  # only when left empty
    else:
        for rel, recs in old_files.items():
            if rel not in new and (dest / rel).is_file():
                final[rel] = recs
    write_atomic(dest / MANIFEST, Manifest(final).to_json())
    shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def updating(directory: str | Path) -> Iterator[Path]:
    """Stage files to add to an existing results directory (``plot``, ``report``).

    Yields a staging directory; on normal exit its files are moved into ``directory`` and
    listed in the manifest (replacing only unchanged files quadilc wrote).
    """
    d = Path(directory).absolute()
    if Manifest.read(d) is None:
        raise ResultsDirError(f"{directory}: no quadilc manifest; not a results directory")
    _clean_stale(d, STAGING)
    staging = d / f"{STAGING}{os.getpid()}-{secrets.token_hex(4)}"
    try:
        staging.mkdir()
        (staging / MARKER).write_text(json.dumps({
            "pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}))
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        raise ResultsDirError(f"{directory}: cannot write there: {exc.strerror or exc}") \
            from None
    try:
        yield staging
        commit(staging, d, replace=False, label=str(directory))
    finally:
        shutil.rmtree(staging, ignore_errors=True)


# ---- what is written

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
    """The ``summary.json`` document of ``result``."""
    return {
        "name": result.name, "config": result.raw_config, "trials": result.trials,
        "seed": result.seed, "versions": _versions(), "git_commit": _git_commit(),
        "wall_time_s": wall_time,
        "controllers": {
            name: {"wall_time_s": run.wall_time,
                   "trials": [{"iteration": t.trial + 1, "status": t.status.kind.value,
                               "status_time": t.status.time, "reason": t.status.reason,
                               "horizon_s": float(t.times[-1]),
                               "rmse": t.rmse().tolist(), "rmse_3d": t.rmse_3d(),
                               "max_error": t.max_error(),
                               "events": list(t.events),
                               "diagnostics": dataclasses.asdict(t.diagnostics),
                               # flat copies of the diagnostics read by older tools
                               "qp_failures": t.diagnostics.qp_failures,
                               "saturated_steps": t.diagnostics.saturated_steps,
                               "rolled_back": t.diagnostics.rolled_back,
                               "learning_gain": t.diagnostics.learning_gain,
                               "repeating_error": t.diagnostics.repeating_error,
                               "constraint_activity": t.diagnostics.constraint_activity}
                              for t in run.trials]}
            for name, run in result.runs.items()},
    }


def rmse_rows(result: ExperimentResult) -> list[list[str]]:
    """The rows of ``rmse.csv`` (without its header :data:`RMSE_COLUMNS`)."""
    return [[name, str(t.trial + 1), *(f"{v:.6g}" for v in t.rmse()), t.status.kind.value,
             f"{float(t.times[-1]):.6g}"]
            for name, run in result.runs.items() for t in run.trials]


def _stage_results(tmp: Path, result: ExperimentResult, wall_time: float) -> None:
    with open(tmp / "rmse.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RMSE_COLUMNS)
        w.writerows(rmse_rows(result))
    (tmp / "summary.json").write_text(json.dumps(summary(result, wall_time), indent=2))
    (tmp / "logs").mkdir()
    for name, run in result.runs.items():
        arrays: dict[str, np.ndarray] = {}
        for t in run.trials:
            j = t.trial
            arrays[f"trial{j}_times"] = t.times
            arrays[f"trial{j}_states"] = t.states
            arrays[f"trial{j}_reference"] = t.reference
            arrays[f"trial{j}_reference_yaw"] = t.reference_yaw
            arrays[f"trial{j}_inputs"] = t.inputs
            arrays[f"trial{j}_applied_inputs"] = t.applied_inputs
            arrays[f"trial{j}_disturbances"] = t.disturbances
            arrays[f"trial{j}_measurements"] = t.measurements
            arrays[f"trial{j}_rotor_states"] = t.rotor_states
            arrays[f"trial{j}_plant_states"] = t.plant_states
        # stored, not deflated: float64 trajectories deflate by only about a fifth, and
        # compressing them took ~0.6 s of CPU per `quadilc reproduce` (a tenth of its target)
        np.savez(tmp / "logs" / f"{name}.npz", **arrays)  # type: ignore[arg-type]


def write_results(result: ExperimentResult, out: str | Path, wall_time: float,
                  extra: Callable[[Path], object] | None = None) -> Path:
    """Write ``result`` into ``out`` (see the module docstring); ``extra(dir)`` may add files.

    Prefer :func:`reserve` before flying, so that a bad ``out`` is refused before the flight.
    """
    with reserve(out) as r:
        return r.write(result, wall_time, extra)


# ---- reading back

def _verified(d: Path, manifest: Manifest, rel: str, directory: str | Path) -> Path:
    path = d / rel
    if rel not in manifest.files:
        raise ResultsDirError(f"{directory}: corrupt results ({rel} is not in the manifest)")
    if not path.is_file():
        raise ResultsDirError(f"{directory}: corrupt results ({rel} is missing)")
    if not manifest.accepts(rel, path):
        raise ResultsDirError(f"{directory}: corrupt results ({rel} changed since quadilc "
                              "wrote it)")
    return path


def _complete(directory: str | Path) -> Manifest:
    """The manifest of a complete results directory (else a ResultsDirError)."""
    d = Path(directory)
    manifest = Manifest.read(d)
    if manifest is None:
        why = "no summary.json" if not (d / "summary.json").exists() else "no quadilc manifest"
        raise ResultsDirError(f"{directory}: {why}; not a quadilc results directory")
    if not manifest.complete:
        raise ResultsDirError(f"{directory}: incomplete results (a write was interrupted); "
                              "run the experiment again")
    return manifest


def load_config_flown(directory: str | Path) -> dict[str, Any]:
    """The scenario document a results directory was flown from (as written, not parsed),
    its ``summary.json`` checked against the manifest; the logs are not read."""
    manifest = _complete(directory)
    try:
        summ = json.loads(_verified(Path(directory), manifest, "summary.json",
                                    directory).read_text())
        config = summ["config"]
        if not isinstance(config, dict):
            raise TypeError("config is not a table")
    except ResultsDirError:
        raise
    except (KeyError, OSError, ValueError, TypeError) as exc:
        raise ResultsDirError(f"{directory}: corrupt results ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    return config


def load_results(directory: str | Path) -> ExperimentResult:
    """Read a results directory back (for redrawing plots and reports), checking every file
    read against the manifest. The scenario document is returned as written, not parsed."""
    from quadilc.control.base import ControlDiagnostics
    from quadilc.sim.result import ExitKind, ExitStatus, TrialResult

    d = Path(directory)
    manifest = _complete(directory)
    diag_fields = {f.name for f in dataclasses.fields(ControlDiagnostics)}
    try:
        summ = json.loads(_verified(d, manifest, "summary.json", directory).read_text())
        result = ExperimentResult(str(summ["name"]), dict(summ["config"]), int(summ["trials"]),
                                  int(summ.get("seed", 0)))
        for name, info in summ["controllers"].items():
            path = _verified(d, manifest, f"logs/{name}.npz", directory)
            with np.load(path) as npz:
                logs = {k: npz[k] for k in npz.files}  # read whole: a damaged member fails here
            trials = []
            for t in info["trials"]:
                j = int(t["iteration"]) - 1  # trials of a continued run number on
                states = logs[f"trial{j}_states"]
                status = ExitStatus(ExitKind(t["status"]), t["status_time"], t["reason"])
                stored = t.get("diagnostics", t)
                diag = ControlDiagnostics(**{k: v for k, v in stored.items()
                                             if k in diag_fields})
                inputs = logs[f"trial{j}_inputs"]
                trials.append(TrialResult(
                    times=logs[f"trial{j}_times"], states=states,
                    reference=logs[f"trial{j}_reference"],
                    reference_yaw=logs[f"trial{j}_reference_yaw"], inputs=inputs,
                    applied_inputs=logs[f"trial{j}_applied_inputs"],
                    disturbances=logs[f"trial{j}_disturbances"], status=status, trial=j,
                    diagnostics=diag, events=tuple(t.get("events", ())),
                    measurements=logs[f"trial{j}_measurements"],
                    rotor_states=logs[f"trial{j}_rotor_states"],
                    plant_states=logs[f"trial{j}_plant_states"]))
            result.runs[name] = ControllerRun(name, trials, float(info["wall_time_s"]))
    except ResultsDirError:
        raise
    except (KeyError, OSError, ValueError, TypeError, AttributeError, EOFError,
            zipfile.BadZipFile, zlib.error) as exc:
        raise ResultsDirError(f"{directory}: corrupt results ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    return result
