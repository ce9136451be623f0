"""Run every quadilc benchmark in turn: ``python benchmarks/run_all.py [--json DIR]``.

Each benchmark prints its figures with its peer's, measured in the same run; with ``--json
DIR`` each also writes ``DIR/<name>.json`` (DIR is created; existing files are not
overwritten). Takes several minutes (the 200,000-sample learning update alone takes minutes).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: The benchmarks, in the order they run: name -> module in this directory.
BENCHMARKS = {"sim": "bench_sim", "mpc": "bench_mpc", "step": "bench_step",
              "learning": "bench_learning", "batch": "bench_batch"}


def run(name: str, argv: list[str]) -> int:
    """Run one benchmark by its name with its own command-line arguments.

    The first run of a benchmark on a source tree compiles its kernels (a minute or more,
    with nothing printed meanwhile): it says so first, as every quadilc command does."""
    from quadilc._kernel_cache import is_warm, mark_warm

    key = f"bench-{name}"
    if not is_warm(key):
        print(f"quadilc bench {name}: compiling kernels (first run on this source tree, a "
              "minute or more); later runs reuse them", file=sys.stderr, flush=True)
    module = importlib.import_module(BENCHMARKS[name])
    code = int(module.main(argv))
    if code == 0:
        mark_warm(key)
    return code


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", metavar="DIR", default=None, help="write DIR/<name>.json")
    args = p.parse_args(argv)
    out = None
    if args.json is not None:
        out = Path(args.json)
        # every figure's file checked before the first benchmark runs
        if out.exists() and not out.is_dir():
            p.error(f"--json: {out} is a file, expected a directory")
        taken = [out / f"{name}.json" for name in BENCHMARKS if (out / f"{name}.json").exists()]
        if taken:
            p.error(f"--json: {taken[0]} exists; not overwriting it")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            p.error(f"--json: cannot make {out}: {exc.strerror}")
    code = 0
    for name in BENCHMARKS:
        extra = [] if out is None else ["--json", str(out / f"{name}.json")]
        code = max(code, run(name, extra))
        print()
    return code


if __name__ == "__main__":
    sys.exit(main())
