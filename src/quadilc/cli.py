"""Command line: ``quadilc reproduce | run | check | plot | bench``.

Bad input gives one line naming the key and the problem on stderr and exit status 2; no
traceback, nothing half-written.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from quadilc.experiments.config import ConfigError, ExperimentConfig, load_config, read_toml

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "paper.toml"


def _progress_bar(cfg: ExperimentConfig):  # type: ignore[no-untyped-def]
    total = cfg.trials * len(cfg.controllers)
    if not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="trial", file=sys.stderr, leave=False)

    def tick(name: str, trial: int) -> None:
        bar.set_description(name)
        bar.update(1)

    return bar, tick


def _fly(cfg: ExperimentConfig, out: Path | None) -> int:
    from quadilc.experiments.runner import run_experiment
    from quadilc.report.plots import plot_all
    from quadilc.report.store import write_results
    from quadilc.report.tables import convergence_table, rmse_table

    bar, tick = _progress_bar(cfg)
    start = time.perf_counter()
    result = run_experiment(cfg, tick)
    if bar is not None:
        bar.close()
    print(f"{cfg.name}: {cfg.trials} trials x {len(cfg.controllers)} controllers")
    print(rmse_table(result))
    print()
    print(convergence_table(result))
    if out is not None:
        dest = write_results(result, out, time.perf_counter() - start,
                             extra=lambda tmp: plot_all(result, tmp))
        print(f"\nresults in {dest} ({time.perf_counter() - start:.1f} s)")
    failed = [f"{n} trial {t.trial + 1}: {t.status}" for n, r in result.runs.items()
              for t in r.trials if not t.status.ok]
    for line in failed:
        print(f"note: {line}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.iterations is not None:
        if args.iterations < 1:
            raise ConfigError(f"--iterations: must be >= 1, got {args.iterations}")
        cfg = ExperimentConfig(cfg.name, cfg.scenario, cfg.model, cfg.controllers,
                               args.iterations, cfg.seed, cfg.raw)
    return _fly(cfg, Path(args.out))


def _cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    return _fly(cfg, Path(args.out) if args.out else None)


def _cmd_check(args: argparse.Namespace) -> int:
    path = Path(args.config)
    if path.is_file() and "base" in _toml_keys(path):  # a sweep file names its base scenario
        from quadilc.experiments.sweep import load_sweep

        spec = load_sweep(path)
        print(f"{args.config}: ok (sweep {spec.name}, {len(spec.tasks)} tasks)")
        return 0
    cfg = load_config(path)
    sc = cfg.scenario
    print(f"{args.config}: ok ({type(sc.reference).__name__}, {sc.grid.steps} steps, "
          f"{cfg.trials} trials, controllers {', '.join(cfg.controllers)})")
    return 0


def _toml_keys(path: Path) -> set[str]:
    try:
        return set(read_toml(path))
    except ConfigError:
        return set()  # load_config reports the problem


def _cmd_plot(args: argparse.Namespace) -> int:
    from quadilc.report.plots import plot_all
    from quadilc.report.store import ResultsDirError, load_results

    out = Path(args.dir)
    try:
        result = load_results(out)
    except ResultsDirError as exc:
        raise ConfigError(str(exc)) from None
    for p in plot_all(result, out):
        print(p)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from quadilc.report.html import write_report
    from quadilc.report.store import ResultsDirError, load_results

    try:
        result = load_results(Path(args.dir))
    except ResultsDirError as exc:
        raise ConfigError(str(exc)) from None
    print(write_report(result, args.dir))
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from quadilc.experiments.registry import make_controller
    from quadilc.learning.analysis import analyze_learning
    from quadilc.learning.controller import LearningController
    from quadilc.sim.runner import run_trial

    cfg = load_config(args.config)
    sc = cfg.scenario
    window = int(round(args.window / sc.grid.control_period))
    if window < 2:
        raise ConfigError(f"--window: must cover at least two control periods, got {args.window}")
    print(f"Convergence of the learning laws at their first update, lifted model of the closed "
          f"loop flown in trial 1 ({args.window} s window)")
    print(f"{'controller':<22}{'law':<18}{'rho(Q(I-LP))':>14}{'||Q(I-LP)||2':>14}"
          f"{'||I-PL||2':>11}")
    for name in cfg.controllers:
        ctl = make_controller(name, sc.reference, cfg.model, sc.grid.control_period,
                              sc.grid.duration)
        if not isinstance(ctl, LearningController):
            continue
        run_trial(sc, ctl)
        if ctl.last_record is None:
            print(f"{name:<22}trial 1 did not complete; nothing to analyze")
            continue
        a = analyze_learning(ctl, ctl.last_record, window)
        f = a.figures
        err = "-" if np.isnan(a.error_norm) else f"{a.error_norm:.4f}"
        print(f"{name:<22}{a.law:<18}{f.spectral_radius:14.4f}{f.norm:14.4f}{err:>11}"
              f"{'  (' + a.note + ')' if a.note else ''}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from quadilc.experiments.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(spec.tasks), unit="task", file=sys.stderr, leave=False)
    start = time.perf_counter()
    rows = run_sweep(spec, args.out, args.scheduler,
                     "sequential" if args.sequential else "dask",
                     on_done=(lambda row: bar.update(1)) if bar is not None else None)
    if bar is not None:
        bar.close()
    print(f"{spec.name}: {len(rows)} of {len(spec.tasks)} tasks stored in {args.out} "
          f"({time.perf_counter() - start:.1f} s)")
    print((Path(args.out) / "summary.csv").read_text(), end="")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    # the benchmarks live beside the package in a source checkout (they use the public API
    # only, like a user's script); a wheel install has none
    bench_dir = Path(__file__).resolve().parents[2] / "benchmarks"
    if not (bench_dir / "run_all.py").is_file():
        print("quadilc: error: bench: no benchmarks/ directory beside this installation; "
              "run it from a source checkout (git clone, then pip install -e '.[bench]')",
              file=sys.stderr)
        return 2
    sys.path.insert(0, str(bench_dir))
    import run_all  # type: ignore[import-not-found]

    if args.which == "all":
        return int(run_all.main(args.rest))
    return int(run_all.run(args.which, args.rest))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadilc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reproduce", help="fly the paper's experiment for every controller")
    p.add_argument("--iterations", type=int, default=None, help="trials (default: config)")
    p.add_argument("--out", default="results", help="results directory (default: results)")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help=argparse.SUPPRESS)
    p.set_defaults(func=_cmd_reproduce)
    p = sub.add_parser("run", help="fly any scenario file")
    p.add_argument("config")
    p.add_argument("--out", default=None)
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("check", help="validate a scenario file")
    p.add_argument("config")
    p.set_defaults(func=_cmd_check)
    p = sub.add_parser("plot", help="redraw the plots of a results directory")
    p.add_argument("dir")
    p.set_defaults(func=_cmd_plot)
    p = sub.add_parser("report", help="write DIR/report.html (self-contained, offline)")
    p.add_argument("dir")
    p.set_defaults(func=_cmd_report)
    p = sub.add_parser("analyze", help="convergence figures of each learning law")
    p.add_argument("config")
    p.add_argument("--window", type=float, default=2.0, help="seconds analyzed (default 2)")
    p.set_defaults(func=_cmd_analyze)
    p = sub.add_parser("sweep", help="Monte Carlo sweep on Dask, resumable")
    p.add_argument("sweep")
    p.add_argument("--out", required=True, help="results directory (resumed if it exists)")
    p.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of a Dask scheduler")
    p.add_argument("--sequential", action="store_true", help="run in this process, no Dask")
    p.set_defaults(func=_cmd_sweep)
    p = sub.add_parser("bench", help="benchmarks against their peers (source checkout only)")
    p.add_argument("which", choices=("sim", "mpc", "step", "learning", "batch", "all"))
    p.add_argument("rest", nargs=argparse.REMAINDER,
                   help="the benchmark's own options, e.g. --repeats N --json PATH")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"quadilc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadilc: interrupted", file=sys.stderr)
        return 130


