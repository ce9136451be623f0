"""Run every quadilc benchmark: ``python benchmarks/run_all.py [--json PATH]``."""

from __future__ import annotations

import sys

from quadilc.bench import main

if __name__ == "__main__":
    raise SystemExit(main(["all", *sys.argv[1:]]))
