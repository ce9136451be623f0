"""Mutation testing of quadilc with cosmic-ray: ``make mutation`` (docs/testing.md).

For each module of ``modules.toml`` this copies the tree into a work directory (the
checkout itself is never mutated), lists cosmic-ray's mutants of the module, keeps the
realistic ones (no bitwise, modulo or power operators, no decorator removal), optionally
a seeded random sample of them, checks that the module's tests pass unmutated, then runs
the tests against every kept mutant and reports killed / survived per module with the
survivors' diffs.

Numba: kernels are compiled with bounds checks (``NUMBA_BOUNDSCHECK=1``); quadilc names
its kernel cache after a hash of every kernel source (``quadilc/_kernel_cache.py``), so a
mutant of a kernel is compiled afresh and a stale kernel is never loaded; the cache lives in
the work directory (``NUMBA_CACHE_DIR``) and a mutant's compiled kernels are deleted after
its run (``mutant_tests.py``).

    python tests/mutation/run.py [--modules control/cascade.py,...] [--sample N]
                                 [--seed S] [--jobs J] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import sqlite3
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent

#: cosmic-ray operators left out: replacements by bitwise, shift, modulo, floor-division or
#: power operators (and of bitwise operators, i.e. flag arithmetic), identity/membership
#: tests swapped for orderings, and decorator removal (an ``@njit`` dropped is the same
#: function, only slower). What remains are the slips a person makes: + for -, * for /,
#: < for <=, a negation, a constant, a loop or a branch that never runs, an exception
#: that is not caught.
EXCLUDE = [
    r"core/ReplaceBinaryOperator_\w+_(BitOr|BitAnd|BitXor|LShift|RShift|FloorDiv|Mod|Pow)$",
    r"core/ReplaceBinaryOperator_(BitOr|BitAnd|BitXor|LShift|RShift|FloorDiv|Mod|Pow)_\w+$",
    r"core/ReplaceComparisonOperator_(Eq|NotEq|Lt|LtE|Gt|GtE)_(Is|IsNot|In|NotIn)$",
    r"core/ReplaceComparisonOperator_(Is|IsNot|In|NotIn)_(Eq|NotEq|Lt|LtE|Gt|GtE)$",
    r"core/ReplaceComparisonOperator_(Is|IsNot)_(In|NotIn)$",
    r"core/ReplaceComparisonOperator_(In|NotIn)_(Is|IsNot)$",
    r"core/ReplaceUnaryOperator_\w*Invert\w*$",
    r"core/RemoveDecorator$",
]


def _copy_tree(dest: Path) -> None:
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis", "*.egg-info")
    for name in ("src", "tests", "configs", "examples"):
        if (ROOT / name).exists():
            shutil.copytree(ROOT / name, dest / name, ignore=ignore)
    for name in ("pyproject.toml",):
        shutil.copy2(ROOT / name, dest / name)


def _refresh_tests(dest: Path) -> None:
    """The checkout's tests and source into a work tree (copies keep their times, so the
    compiled kernels of the unmutated source stay valid; a mutant left by a killed run is
    undone)."""
    for name in ("tests", "src"):
        shutil.rmtree(dest / name)
        shutil.copytree(ROOT / name, dest / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis"))


def _slug(module: str) -> str:
    return module.replace("/", "-").removesuffix(".py")


def _config(work: Path, module: str, tests: list[str], timeout: float) -> Path:
    runner = f"{sys.executable} tests/mutation/mutant_tests.py {' '.join(tests)}"
    cfg = work / "cosmic-ray.toml"
    cfg.write_text(
        "[cosmic-ray]\n"
        f'module-path = "src/quadilc/{module}"\n'
        f"timeout = {timeout}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(runner)}\n"
        "[cosmic-ray.distributor]\n"
        'name = "local"\n')
    return cfg


def _select(session: Path, sample: int | None, seed: int, module: str) -> tuple[int, int]:
    """Mark excluded operators (and, with ``sample``, all but a seeded sample) skipped.
    Returns (mutants cosmic-ray made, mutants kept)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    exclude = re.compile("|".join(f"(?:{e})" for e in EXCLUDE))
    with use_db(str(session), WorkDB.Mode.open) as db:
        items = sorted(db.pending_work_items, key=lambda w: (
            w.mutations[0].start_pos, w.mutations[0].operator_name, w.mutations[0].occurrence))
        keep = [w for w in items if not exclude.match(w.mutations[0].operator_name)]
        if sample is not None and sample < len(keep):
            rng = random.Random(f"{seed}:{module}")
            keep = rng.sample(keep, sample)
        kept = {w.job_id for w in keep}
        skipped = [w.job_id for w in items if w.job_id not in kept]
        if skipped:
            db.set_multiple_results(skipped, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
        return len(items), len(kept)


def _summary(session: Path) -> dict:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    out: dict = {"killed": 0, "survived": 0, "incompetent": 0, "pending": 0, "survivors": []}
    with use_db(str(session), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            m = item.mutations[0]
            if result.test_outcome == TestOutcome.SURVIVED:
                out["survived"] += 1
                out["survivors"].append({
                    "line": m.start_pos[0], "operator": m.operator_name,
                    "function": m.definition_name, "diff": result.diff})
            elif result.test_outcome == TestOutcome.INCOMPETENT:
                out["incompetent"] += 1
            else:
                out["killed"] += 1
        out["pending"] = db.num_work_items - db.num_results
    out["survivors"].sort(key=lambda s: s["line"])
    return out


def run_module(module: str, tests: list[str], args: argparse.Namespace) -> dict:
    state = Path(args.workdir).resolve() / _slug(module)  # the session and its settings
    # the tree mutated and tested: the module's own, or one shared by the modules of this
    # run (run one after the other, they share the unmutated source's compiled kernels)
    work = Path(args.tree).resolve() if args.tree else state
    session = state / "session.sqlite"
    log = state.parent / f"{_slug(module)}.log"
    # kernels compiled with bounds checks: a mutant that indexes past an array raises
    # instead of silently writing over memory (which a test may or may not notice)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(work / ".numba"), NUMBA_BOUNDSCHECK="1",
               PYTHONPATH=str(work / "src"), PYTHONDONTWRITEBYTECODE="1")
    if args.retest_survivors and session.exists():
        _refresh_tests(work)
        _config(state, module, tests, args.timeout)
        with sqlite3.connect(session) as db:
            db.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")
    elif not (args.resume and session.exists()):
        if args.tree and work.exists():
            _refresh_tests(work)
        else:
            _copy_tree(work)
        state.mkdir(parents=True, exist_ok=True)
        session.unlink(missing_ok=True)
        cfg = _config(state, module, tests, args.timeout)
        subprocess.run([str(BIN / "cosmic-ray"), "init", str(cfg), str(session)], cwd=work,
                       env=env, check=True, capture_output=True)
        made, kept = _select(session, args.sample, args.seed, module)
        (state / "selection.json").write_text(json.dumps({"made": made, "kept": kept}))
        # the unmutated tests must pass (and warm the numba cache of the unmutated source)
        base = subprocess.run([sys.executable, "tests/mutation/mutant_tests.py", "--baseline",
                               *tests], cwd=work, env=env, capture_output=True, text=True)
        if base.returncode != 0:
            raise SystemExit(f"{module}: its tests fail unmutated:\n{base.stdout[-3000:]}")
    cfg = state / "cosmic-ray.toml"
    start = time.monotonic()
    with open(log, "a") as f:
        subprocess.run([str(BIN / "cosmic-ray"), "exec", str(cfg), str(session)], cwd=work,
                       env=env, stdout=f, stderr=subprocess.STDOUT, check=False)
    summary = _summary(session)
    summary.update(json.loads((state / "selection.json").read_text()))
    summary["module"] = module
    summary["seconds"] = round(time.monotonic() - start)
    (state.parent / f"{_slug(module)}.json").write_text(json.dumps(summary, indent=2))
    _print_module(summary)
    return summary


def _print_module(s: dict) -> None:
    done = s["killed"] + s["survived"]
    score = f"{100 * s['killed'] / done:.0f} %" if done else "-"
    print(f"{s['module']}: killed {s['killed']} / {done} ({score}); made {s['made']}, kept "
          f"{s['kept']}, incompetent {s['incompetent']}, pending {s['pending']}, "
          f"{s['seconds']} s", flush=True)
    for sv in s["survivors"]:
        print(f"  survived: line {sv['line']} {sv['operator']} in {sv['function']}")


def _report(workdir: Path, modules: list[str]) -> int:
    killed = done = 0
    for m in modules:
        work = workdir / _slug(m)
        if not (work / "session.sqlite").exists():
            continue
        s = _summary(work / "session.sqlite")
        s.update(json.loads((work / "selection.json").read_text()), module=m, seconds="-")
        _print_module(s)
        for sv in s["survivors"]:
            print("\n".join("      " + line for line in (sv["diff"] or "").splitlines()
                            if line.startswith(("-", "+")) and not line.startswith(("---", "+++"))))
        killed += s["killed"]
        done += s["killed"] + s["survived"]
    if done:
        print(f"overall: killed {killed} / {done} ({100 * killed / done:.1f} %)")
    return 0


def main(argv: list[str] | None = None) -> int:
    spec = tomllib.loads((HERE / "modules.toml").read_text())["modules"]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modules", default=",".join(spec),
                    help="comma-separated paths under src/quadilc (default: all of modules.toml)")
    ap.add_argument("--sample", type=int, default=None,
                    help="mutants per module, a seeded random sample (default: all kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1, help="modules run side by side")
    ap.add_argument("--timeout", type=float, default=300.0, help="s per mutant")
    ap.add_argument("--workdir", default=str(ROOT / "build" / "mutation"))
    ap.add_argument("--tree", default=None,
                    help="one work tree for all the modules of this run (run them with "
                         "--jobs 1): the unmutated kernels are compiled once, not per module")
    ap.add_argument("--resume", action="store_true",
                    help="continue the sessions already in --workdir")
    ap.add_argument("--retest-survivors", action="store_true",
                    help="run the survivors of the sessions in --workdir again, against the "
                         "checkout's current tests (after adding tests that should kill them)")
    ap.add_argument("--report", action="store_true",
                    help="only report the sessions in --workdir (with survivors' diffs)")
    args = ap.parse_args(argv)
    modules = [m.strip() for m in args.modules.split(",") if m.strip()]
    for m in modules:
        if m not in spec:
            ap.error(f"--modules: {m} is not in tests/mutation/modules.toml")
    if args.report:
        return _report(Path(args.workdir).resolve(), modules)
    Path(args.workdir).mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda m: run_module(m, spec[m]["tests"], args), modules))
    killed = sum(r["killed"] for r in results)
    done = killed + sum(r["survived"] for r in results)
    print(f"overall: killed {killed} / {done}"
          + (f" ({100 * killed / done:.1f} %)" if done else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
