"""What every benchmark shares: interleaved repeats, medians with their spread, the JSON file.

The machines these run on are shared and noisy, so a figure is never one run: quadilc and its
peer are timed in turn, ``repeats`` times (after a warm-up of each), and each is reported as
the median with the range beside it; a ratio is the median of the per-repeat ratios (the two
runs of one repeat saw the same machine state), with its range too.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from quadilc.cli import DEFAULT_CONFIG
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.config import load_config


def paper_disturbance() -> PaperDisturbance:
    """The paper's disturbance scaled to this vehicle, as ``configs/paper.toml`` sets it."""
    disturbance = load_config(DEFAULT_CONFIG).scenario.disturbance
    assert isinstance(disturbance, PaperDisturbance)
    return disturbance


@dataclass(frozen=True)
class Timing:
    """Wall times of one thing over the repeats, s."""

    name: str
    runs: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    def text(self, scale: float = 1e3, unit: str = "ms", digits: int = 2) -> str:
        """``median [min–max] unit``."""
        lo, hi = min(self.runs), max(self.runs)
        return (f"{self.median * scale:.{digits}f} {unit} "
                f"[{lo * scale:.{digits}f}–{hi * scale:.{digits}f}]")

    def summary(self, scale: float = 1.0) -> dict[str, float]:
        return {"median": self.median * scale, "min": min(self.runs) * scale,
                "max": max(self.runs) * scale, "repeats": len(self.runs)}


@dataclass(frozen=True)
class Ratio:
    """Per-repeat ratios ``peer / quadilc`` (> 1: quadilc is faster)."""

    runs: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.runs)

    def text(self) -> str:
        return f"{self.median:.2f}x [{min(self.runs):.2f}–{max(self.runs):.2f}]"

    def summary(self) -> dict[str, float]:
        return {"median": self.median, "min": min(self.runs), "max": max(self.runs)}


def ratio(peer: Timing, ours: Timing) -> Ratio:
    """``peer / ours`` repeat by repeat."""
    return Ratio(tuple(p / q if q > 0 else float("inf")
                       for p, q in zip(peer.runs, ours.runs, strict=True)))


def interleaved(fns: dict[str, Callable[[], Any]], repeats: int, warmup: int = 1
                ) -> dict[str, Timing]:
    """Time each function ``repeats`` times, in turn (a, b, a, b, ...), after ``warmup`` calls."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    runs: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            runs[name].append(time.perf_counter() - t0)
    return {name: Timing(name, tuple(r)) for name, r in runs.items()}


def machine() -> str:
    """One line on the machine and how busy it is (the load average, 1 min)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{os.cpu_count()} CPUs, load average {load:.1f}"


def parser(description: str, repeats: int) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--repeats", type=_positive_count, default=repeats,
                   help=f"interleaved repeats per figure (default {repeats})")
    p.add_argument("--json", metavar="PATH", default=None, type=json_path,
                   help="also write the figures here (a new file)")
    return p


def json_path(value: str) -> str:
    """``--json``'s path, checked before any figure is measured: a new file in an existing
    directory."""
    dest = Path(value)
    if dest.exists() or dest.is_symlink():
        raise argparse.ArgumentTypeError(f"{dest} exists; not overwriting it")
    if not dest.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{dest.parent} is not a directory")
    return value


def _positive_count(value: str) -> int:
    """``--repeats``' value, refused by the parser (one line, exit 2) unless an integer >= 1."""
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {n}")
    return n


def write_json(path: str | None, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` (nothing when None); refuses to overwrite a file."""
    if path is None:
        return
    dest = Path(path)
    text = json.dumps(payload, indent=2, default=_plain)
    try:
        with open(dest, "x", encoding="utf-8") as fh:  # made since the check: still not ours
            fh.write(text)
    except OSError as exc:
        raise SystemExit(f"--json: {dest}: {exc.strerror}") from None
    print(f"wrote {dest}")


def _plain(obj: object) -> object:
    if isinstance(obj, Timing | Ratio):
        return asdict(obj)
    if hasattr(obj, "item"):
        return obj.item()  # type: ignore[attr-defined]
    raise TypeError(f"not JSON: {type(obj).__name__}")


# ---- a clock inside compiled code: the CPU's cycle counter, calibrated against perf_counter
from llvmlite import ir  # noqa: E402
from numba import njit, types  # noqa: E402
from numba.core import cgutils  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


@intrinsic
def cycles(typingctx):  # type: ignore[no-untyped-def]
    """The CPU's cycle counter (``llvm.readcyclecounter``), callable from compiled code: times
    one call inside a compiled loop, without the call from Python around it."""
    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), []),
                                            "llvm.readcyclecounter")
        return builder.call(fn, [])

    return types.int64(), codegen


@njit(cache=True)
def _spin(n):  # type: ignore[no-untyped-def]
    c0 = cycles()
    x = 0.0
    for i in range(n):
        x += 1e-9 * i
    return cycles() - c0, x


def cycles_per_second() -> float:
    """Cycle-counter ticks per second: the best of a few 20 ms calibrations (the counter of
    current x86 CPUs ticks at a constant rate)."""
    _spin(10)
    best = []
    for _ in range(5):
        t0 = time.perf_counter()
        ticks, _ = _spin(5_000_000)
        best.append(ticks / (time.perf_counter() - t0))
    return float(max(best))
