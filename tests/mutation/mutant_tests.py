"""The test command cosmic-ray runs for each mutant (run from a work directory of run.py).

Runs pytest on the given tests, stopping at the first failure; its exit status is the
verdict (0: the mutant survived). Kernels compiled for a mutant (a cache directory named
by a source hash other than the unmutated one, recorded by ``--baseline``) are deleted
afterwards, so the work directory does not grow by a full kernel cache per mutant.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

WORK = Path.cwd()
BASELINE = WORK / ".numba-baseline"


def main(argv: list[str]) -> int:
    baseline = bool(argv) and argv[0] == "--baseline"
    tests = argv[1:] if baseline else argv
    env = dict(os.environ, PYTHONPATH=str(WORK / "src"))
    cache = Path(env.setdefault("NUMBA_CACHE_DIR", str(WORK / ".numba")))
    code = subprocess.call([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                            "--hypothesis-seed=0", "-o", "addopts=", *tests], env=env, cwd=WORK)
    if baseline:
        kept = sorted(p.name for p in cache.iterdir()) if cache.is_dir() else []
        BASELINE.write_text("\n".join(kept))
    elif cache.is_dir():
        keep = set(BASELINE.read_text().split()) if BASELINE.exists() else set()
        for p in cache.iterdir():
            if p.name not in keep:
                shutil.rmtree(p, ignore_errors=True)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
