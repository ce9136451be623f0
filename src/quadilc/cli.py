"""quadilc: fly, check, sweep, analyze and report quadrotor MPC + ILC experiments.

Commands: reproduce, run, check, plot, report, analyze, sweep, bench (``quadilc COMMAND
--help`` for each, with an example). Bad input gives one line naming the key and the problem
on stderr and exit status 2, before anything is flown; no traceback, nothing half-written.
Ctrl-C stops with one line and exit status 130.
"""

from __future__ import annotations

import argparse
import copy
import gc
import json
import math
import os
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quadilc import __version__
from quadilc.experiments import runner  # at import: its idle-CPU reading starts
from quadilc.experiments.config import (
    ConfigError,
    ExperimentConfig,
    load_config,
    parse_config,
    read_toml,
)
from quadilc.sim.result import TrialResult

LITERAL_CONFIG = Path(__file__).resolve().parent / "configs" / "paper-literal.toml"
DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "paper.toml"

#: Wall seconds a cold cache adds to a run (measured on two idle cores of a 2.x GHz x86
#: server, side-by-side workers, docs/architecture.md "Compile time"): the feedback
#: kernels (a cold pid + mpc run, 49 s), then what the learning ones add (a cold reproduce,
#: 92.5 s and 129 s in two runs, less that). The longest chain one worker compiles, not the
#: CPU time of all of them.
COMPILE_SECONDS_FEEDBACK = 50
COMPILE_SECONDS_LEARNING = 60


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


_WARMING: list[str] = []  # kernel sets this command compiles; marked warm when it succeeds


def _compile_notice(cfg: ExperimentConfig | None, controllers: Any = ()) -> None:
    """Say so when an experiment's kernels are not compiled yet (the run sits still
    meanwhile). Which kernels a run compiles depends on its controllers, plant and command
    output, so each such set is marked warm on its own once a command has flown it.
    ``cfg`` None: a sweep, known by its ``controllers`` only."""
    from quadilc._kernel_cache import is_warm
    from quadilc.experiments.registry import LEARNING

    if cfg is not None:
        controllers = cfg.controllers
    where = [] if cfg is None else [type(cfg.scenario.params).__name__, cfg.output]
    key = "-".join([*where, *sorted(controllers)])
    _WARMING.append(key)
    if is_warm(key):
        return
    _say(f"quadilc: compiling kernels (first run, about "
         f"{compile_estimate(any(c in LEARNING for c in controllers))}); later runs reuse them")


def compile_estimate(learning: bool) -> str:
    """How long a cold cache makes a run wait, as the compile notice says it: feedback
    kernels only, or ``learning`` ones too."""
    seconds = COMPILE_SECONDS_FEEDBACK + (COMPILE_SECONDS_LEARNING if learning else 0)
    return f"{seconds} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def _trial_line(name: str, trial: TrialResult, trials: int) -> str:
    """One progress line: controller, trial, RMSE, and how the trial ended."""
    head = f"{name} trial {trial.trial + 1}/{trials}: RMSE {1000 * trial.rmse_3d():.3g} mm"
    if trial.diagnostics.learning_step == 0.0 and trial.trial + 1 < trials:
        # said where it matters: a learner far from its path can find no step at all
        head += ", no learning step found for the next trial"
    if trial.status.ok:
        return f"{head} (completed)"
    return f"{head} over the first {float(trial.times[-1]):.2f} s only ({trial.status})"


class _Progress:
    """A tqdm bar on a terminal; otherwise (a pipe, a CI log) one line per trial on stderr."""

    def __init__(self, total: int, unit: str):
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit=unit, file=sys.stderr, leave=False)

    def step(self, label: str, line: str) -> None:
        if self.bar is not None:
            self.bar.set_description(label)
            self.bar.update(1)
        else:
            _say(line)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


#: The sections of a scenario document that are not the flight itself: its name, its trials
#: and controllers, the run's limits and the safety bounds. ``--continue`` refuses a results
#: directory flown with any other section different.
_NOT_THE_FLIGHT = frozenset({"name", "description", "experiment", "limits", "bounds"})


def _first_differing_key(theirs: Any, ours: Any, where: str) -> tuple[str, Any, Any] | None:
    """The first key (dotted) at which two parsed documents differ, with both values."""
    if isinstance(theirs, dict) and isinstance(ours, dict):
        for key in [*theirs, *(k for k in ours if k not in theirs)]:
            found = _first_differing_key(theirs.get(key, "(absent)"),
                                         ours.get(key, "(absent)"),
                                         f"{where}.{key}" if where else str(key))
            if found is not None:
                return found
        return None
    return None if theirs == ours else (where, theirs, ours)


def _same_flight(resume: Path, cfg: ExperimentConfig) -> None:
    """Refuse, naming the key, a results directory flown on another flight than ``cfg``'s:
    another vehicle, disturbance, noise, sensing, faults, start... (the memory's own
    provenance covers the controller, its model, the reference and the grid only)."""
    from quadilc.report.store import ResultsDirError, load_config_flown

    try:
        flown = load_config_flown(resume)
    except ResultsDirError as exc:
        raise ConfigError(f"--continue: {exc}") from None
    ours = json.loads(json.dumps(cfg.raw))  # as summary.json holds it (lists, not tuples)
    found = _first_differing_key(
        {k: v for k, v in flown.items() if k not in _NOT_THE_FLIGHT},
        {k: v for k, v in ours.items() if k not in _NOT_THE_FLIGHT}, "")
    if found is not None:
        key, theirs, mine = found
        raise ConfigError(f"--continue: {resume} was flown with {key} = {theirs!r}; this "
                          f"config has {mine!r}")


def _memories(resume: Path | None, cfg: ExperimentConfig) -> dict[str, tuple[Path, int]]:
    """The saved learning memories of a previous results directory, checked before flying,
    with the trials each had learned from."""
    if resume is None:
        return {}
    from quadilc.experiments.registry import LEARNING
    from quadilc.learning.controller import LearningController

    found = {}
    for name in cfg.controllers:
        if name in LEARNING:
            path = resume / "memory" / f"{name}.npz"
            if not path.is_file():
                raise ConfigError(f"--continue: {resume} holds no learning memory of {name!r} "
                                  f"({path} is missing)")
            learner = cfg.controller(name)
            assert isinstance(learner, LearningController)
            learner.load(path)  # learned on this flight? (refused before flying)
            found[name] = (path, learner.trials_done)
    if not found:
        raise ConfigError(f"--continue: {cfg.name} flies no learning controller")
    _same_flight(resume, cfg)
    return found


def _fly(cfg: ExperimentConfig | Callable[[], ExperimentConfig], out: Path | None,
         review: bool = False, resume: Path | None = None) -> int:
    """Fly ``cfg`` (or the configuration ``cfg()`` loads, after ``out`` is checked), print
    the tables and, with ``out``, write the results there."""
    from quadilc.report.store import reserve

    # a bad --continue is refused before --out is touched
    memories = {} if callable(cfg) else _memories(resume, cfg)
    # everything about --out is checked (and its staging directory made) before flying
    reservation = reserve(out) if out is not None else None
    progress = after = None
    try:
        if callable(cfg):
            cfg = cfg()
            memories = _memories(resume, cfg)
        _compile_notice(cfg)
        trials = cfg.trials
        bar = progress = _Progress(trials * len(cfg.controllers), "trial")

        def tick(name: str, t: TrialResult) -> None:
            # a continued learner numbers its trials on from the memory's: "trial 3/4"
            bar.step(name, _trial_line(name, t, trials + memories.get(name, (None, 0))[1]))

        def setup(name: str, ctl: Any) -> None:
            if name in memories:
                ctl.load(memories[name][0])

        def finish(name: str, ctl: Any) -> None:
            # runs where the controller flew (maybe a worker process): straight to staging
            if reservation is not None and hasattr(ctl, "save"):
                (reservation.staging / "memory").mkdir(exist_ok=True)
                ctl.save(reservation.staging / "memory" / f"{name}.npz")

        def meanwhile() -> None:
            if reservation is not None:
                import quadilc.report.plots  # noqa: F401 - matplotlib, while the workers fly

        start = time.perf_counter()
        after = _AfterFlight(cfg, review, reservation, start, progress.close)
        result = runner.run_experiment(cfg, tick, setup, finish, runner.default_workers(),
                                       meanwhile, after.landed)
        # every finish has returned: the learning memories are in the staging directory
        if reservation is not None:
            dest = reservation.write(result, after.elapsed, extra=after.complete)
            print(f"\nresults in {dest} ({time.perf_counter() - start:.1f} s)")
    finally:
        if progress is not None:
            progress.close()
        if after is not None:
            after.close()
        if reservation is not None:
            reservation.release()
    failed = [f"{n} trial {t.trial + 1}: {t.status}" for n, r in result.runs.items()
              for t in r.trials if not t.status.ok]
    for line in failed:
        print(f"note: {line}")
    return 0


class _AfterFlight:
    """What ``run``/``reproduce`` do once every trial has landed: print the tables, compute
    the review and start rendering the figures into the staging directory (forked), while
    the workers may still be saving learning memories; :meth:`complete` finishes the
    staging directory before it is committed."""

    def __init__(self, cfg: ExperimentConfig, review: bool, reservation: Any, start: float,
                 close_progress: Callable[[], None]):
        self.cfg, self.review, self.reservation, self.start = cfg, review, reservation, start
        self.close_progress = close_progress
        self.elapsed = 0.0  # s from the start of the flight to the figures' start
        self.figures: Any = None  # the review's figures
        self.pending: Any = None  # the PNG figures being rendered

    def landed(self, result: Any) -> None:
        from quadilc.report.tables import convergence_table, peaks_table, rmse_table

        cfg = self.cfg
        self.close_progress()
        print(f"{cfg.name}: {cfg.trials} trials x {len(cfg.controllers)} controllers")
        print(rmse_table(result))
        print()
        print(convergence_table(result))
        print()
        print(peaks_table(result.runs))
        if self.review:
            from quadilc.analysis.review import format_review, review_config
            from quadilc.experiments.registry import make_controller

            self.figures = review_config(cfg, make_controller)
            print()
            print(format_review(self.figures))
        self.elapsed = time.perf_counter() - self.start
        if self.reservation is not None:
            from quadilc.report.plots import start_figures

            # rendered in forked processes while the memories and the logs are written
            self.pending = start_figures(result, self.reservation.staging)

    def complete(self, tmp: Path) -> None:
        if self.pending is not None:
            self.pending.wait()
        if self.figures is not None:
            from quadilc.analysis.review import write_review

            write_review(self.figures, tmp)

    def close(self) -> None:
        """Stop the figures' renderers if the results were not written."""
        if self.pending is not None:
            self.pending.close()


def _cmd_reproduce(args: argparse.Namespace) -> int:
    def config() -> ExperimentConfig:
        cfg = load_config(LITERAL_CONFIG if args.literal else args.config)
        if args.iterations is not None:
            raw = copy.deepcopy(cfg.raw)
            raw.setdefault("experiment", {})["trials"] = args.iterations
            try:  # held to the same limits as the file
                cfg = parse_config(raw, cfg.name)
            except ConfigError as exc:
                raise ConfigError(f"--iterations: {exc}") from None
        return cfg

    if args.iterations is not None and args.iterations < 1:
        raise ConfigError(f"--iterations: must be >= 1, got {args.iterations}")
    # the shipped configuration is loaded (and its controllers built) after --out is checked
    return _fly(config, Path(args.out), args.review)


def _cmd_run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    return _fly(cfg, Path(args.out) if args.out else None, args.review,
                Path(args.resume) if args.resume else None)


#: Largest position deviation, m, a replay may show (the issue's bar: logs replay exactly).
REPLAY_TOLERANCE = 1e-9


def _cmd_replay(args: argparse.Namespace) -> int:
    from quadilc.experiments.replay import replay_directory
    from quadilc.report.store import ResultsDirError

    try:
        rows = replay_directory(args.dir)
    except ResultsDirError as exc:
        raise ConfigError(str(exc)) from None
    print(f"{'controller':<22}{'trial':>6}{'periods':>9}{'max |dpos| m':>15}{'max |dx|':>12}")
    for r in rows:
        print(f"{r.controller:<22}{r.trial + 1:>6}{r.periods:>9}{r.position:>15.3e}"
              f"{r.state:>12.3e}")
    worst = max((r.position for r in rows), default=0.0)
    print(f"largest position deviation {worst:.3e} m over {len(rows)} trials")
    if worst > REPLAY_TOLERANCE:
        print(f"quadilc: error: replay deviates by {worst:.3e} m > {REPLAY_TOLERANCE:g} m",
              file=sys.stderr)
        return 1
    return 0


def _cmd_review(args: argparse.Namespace) -> int:
    from quadilc.analysis.review import format_review, review_config
    from quadilc.experiments.registry import make_controller

    cfg = load_config(args.config)
    _compile_notice(cfg)
    print(format_review(review_config(cfg, make_controller)))
    return 0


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


def _cmd_compile(args: argparse.Namespace) -> int:
    """Compile (or load) every kernel the paper's experiment flies, ahead of the first run."""
    from dataclasses import replace

    from quadilc._kernel_cache import cache_dir
    from quadilc.sim.grid import TimeGrid

    cfg = load_config(DEFAULT_CONFIG)
    grid = cfg.scenario.grid
    # two short trials: the feedback kernels fly the first, the learning ones update after it
    short = TimeGrid(0.5, grid.control_period, grid.plant_substeps)
    cfg = replace(cfg, trials=2, scenario=replace(cfg.scenario, grid=short))
    _compile_notice(cfg)
    start = time.perf_counter()
    # side by side as reproduce flies: each worker compiles its controllers' kernels, and
    # the schedule starts the workers on different feedback laws, so none is compiled twice
    runner.run_experiment(cfg, workers=runner.default_workers())
    print(f"kernels ready in {cache_dir()} ({time.perf_counter() - start:.1f} s)")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from quadilc.report.plots import plot_all
    from quadilc.report.store import load_results, updating

    result = load_results(args.dir)
    with updating(args.dir) as staging:
        names = [p.name for p in plot_all(result, staging)]
    for name in names:
        print(Path(args.dir) / name)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from quadilc.report.html import write_report
    from quadilc.report.store import load_results, updating

    result = load_results(args.dir)
    with updating(args.dir) as staging:
        name = write_report(result, staging).name
        (staging / name).chmod(_umask_mode(0o666))  # written 0600 by mkstemp
    print(Path(args.dir) / name)
    return 0


def _umask_mode(mode: int) -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


def _cmd_analyze(args: argparse.Namespace) -> int:
    from quadilc.learning.analysis import analyze_learning
    from quadilc.learning.controller import LearningController
    from quadilc.sim.runner import run_trial

    cfg = load_config(args.config)
    sc = cfg.scenario
    if not (math.isfinite(args.window) and 0 < args.window <= sc.grid.duration):
        raise ConfigError(f"--window: expected seconds in (0, {sc.grid.duration:g}] (the "
                          f"trial's duration), got {args.window}")
    window = int(round(args.window / sc.grid.control_period))
    if window < 2:
        raise ConfigError(f"--window: must cover at least two control periods, got {args.window}")
    _compile_notice(cfg)
    print(f"Convergence of the learning laws at their first update, lifted model of the closed "
          f"loop flown in trial 1 ({args.window} s window); the last column applies the same "
          f"update to the loop of a vehicle whose mass or inertia differs by 20 %")
    print(f"{'controller':<22}{'law':<18}{'rho(Q(I-LP))':>14}{'||Q(I-LP)||2':>14}"
          f"{'||I-PL||2':>11}{'worst ||.||2, model error':>32}")
    for name in cfg.controllers:
        ctl = cfg.controller(name)
        if not isinstance(ctl, LearningController):
            continue
        run_trial(sc, ctl)
        if ctl.last_record is None:
            print(f"{name:<22}trial 1 did not complete; nothing to analyze")
            continue
        a = analyze_learning(ctl, ctl.last_record, window)
        f = a.figures
        err = "-" if np.isnan(a.error_norm) else f"{a.error_norm:.4f}"
        worst = "-"
        if a.robust:
            label, c = max(a.robust, key=lambda r: r[1].norm)
            worst = f"{c.norm:.4f} ({label})"
        print(f"{name:<22}{a.law:<18}{f.spectral_radius:14.4f}{f.norm:14.4f}{err:>11}"
              f"{worst:>32}{'  (' + a.note + ')' if a.note else ''}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from quadilc.experiments.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    _compile_notice(None, {t.controller for t in spec.tasks})
    progress = _Progress(len(spec.tasks), "task")

    def done(row: dict[str, Any]) -> None:
        progress.step(str(row["controller"]),
                      f"task {row['task_id']} {row['controller']} seed {row['seed']}: RMSE "
                      f"{1000 * row['rmse_3d_last']:.3g} mm at trial {row['trials']} "
                      f"({row['status_last']})")

    start = time.perf_counter()
    try:
        rows = run_sweep(spec, args.out, args.scheduler,
                         "sequential" if args.sequential else "dask", on_done=done,
                         connect_timeout=args.connect_timeout,
                         worker_timeout=args.worker_timeout)
    finally:
        progress.close()
    print(f"{spec.name}: {len(rows)} of {len(spec.tasks)} tasks stored in {args.out} "
          f"({time.perf_counter() - start:.1f} s)")
    print((Path(args.out) / "summary.csv").read_text(), end="")
    return 0


BENCHMARKS = ("sim", "mpc", "step", "learning", "batch", "all")


def bench_parser() -> argparse.ArgumentParser:
    """``quadilc bench``'s own parser: the benchmark's name; its options go on to it."""
    p = argparse.ArgumentParser(
        prog="quadilc bench", formatter_class=_formatter,
        description="Benchmarks against their peers, measured in the same run (source "
                    "checkout only; benchmarks/README.md). Options after the name are the "
                    "benchmark's own, e.g. --repeats N, --json PATH (all: --json DIR).",
        epilog="example:\n  quadilc bench sim --json bench.json\n  quadilc bench mpc --help")
    p.add_argument("which", choices=BENCHMARKS, metavar="{" + ",".join(BENCHMARKS) + "}",
                   help="which benchmark (all: every one in turn)")
    return p


def _bench(argv: list[str]) -> int:
    """``quadilc bench NAME [options]``: the benchmark's own parser reads the options."""
    args, rest = bench_parser().parse_known_args(argv[:1])
    rest = argv[1:]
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
        return int(run_all.main(rest))
    return int(run_all.run(args.which, rest))


_EXAMPLES = """\
examples:
  quadilc compile                            compile the kernels once, ahead
  quadilc reproduce                          the paper's experiment -> results/
  quadilc run configs/circle.toml --out results/circle
  quadilc check configs/realistic.toml       validate a scenario (or sweep) file
  quadilc report results                     results/report.html, opens offline
  quadilc sweep configs/sweep-smoke.toml --out sweep-out
  quadilc bench sim                          benchmarks (quadilc bench --help)
"""


def _sub(sub: argparse._SubParsersAction, name: str, summary: str, example: str,
         description: str = "") -> argparse.ArgumentParser:
    """A subcommand whose --help ends with an example."""
    return sub.add_parser(name, help=summary,
                          description=textwrap.fill(description or summary + ".", 79),
                          epilog=f"example:\n  {example}", formatter_class=_formatter)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Examples kept as written; subcommand names measured at the indent they are drawn at
    (argparse measures them two columns short, and wraps the longest onto its own line)."""

    def __init__(self, prog: str):
        super().__init__(prog, max_help_position=28)

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction):
            longest = max((len(a.dest) for a in action._get_subactions()), default=0)
            self._action_max_length = max(self._action_max_length,
                                          longest + self._current_indent + 2)


def _formatter(prog: str) -> argparse.HelpFormatter:
    return _Formatter(prog)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadilc", description=__doc__.splitlines()[0], epilog=_EXAMPLES,
        formatter_class=_formatter)
    parser.add_argument("--version", action="version", version=f"quadilc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands")
    review_help = ("also compute the reviewer's figures (margins, bandwidths, step and gust "
                   "responses; docs/review-figures.md) and write review.json/txt")
    out_help = ("results directory: created, or an empty one, or one holding only quadilc "
                "results (replaced); anything else is refused before flying")
    p = _sub(sub, "reproduce", "fly the paper's experiment for every controller",
             "quadilc reproduce --iterations 10 --out results-10",
             "Fly the paper's experiment (configs/paper.toml: lemniscate, disturbance, six "
             "controllers) and write the tables, logs and figures.")
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help="trials per controller (default: the config's, 5)")
    p.add_argument("--out", type=_directory_path, default="results", metavar="DIR",
                   help=out_help + " (default: results)")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help=argparse.SUPPRESS)
    p.add_argument("--literal", action="store_true",
                   help="the paper's own setting instead (configs/paper-literal.toml: D at "
                        "gain 1 on every channel, unbounded rotors that may push; physically "
                        "unrealizable, the like-for-like comparison with the paper's table)")
    p.add_argument("--review", action="store_true", help=review_help)
    p.set_defaults(func=_cmd_reproduce)
    p = _sub(sub, "run", "fly any scenario file",
             "quadilc run configs/circle.toml --out results/circle",
             "Fly every controller of a scenario file (TOML) for its trials and print the "
             "RMSE tables; with --out, also write the results directory.")
    p.add_argument("config", metavar="SCENARIO.toml", help="scenario file (see configs/)")
    p.add_argument("--out", type=_directory_path, default=None, metavar="DIR",
                   help=out_help + " (default: print only)")
    p.add_argument("--review", action="store_true", help=review_help)
    p.add_argument("--continue", dest="resume", default=None, metavar="DIR",
                   help="continue learning from the memories saved in a previous results "
                        "directory (DIR/memory/*.npz, refused if learned on another flight)")
    p.set_defaults(func=_cmd_run)
    p = _sub(sub, "review", "the figures a controls reviewer asks for, per controller",
             "quadilc review configs/paper.toml",
             "Linearize each feedback controller and the vehicle at hover: gain, phase, disk "
             "and delay margins per input channel, closed-loop bandwidths, and step and gust "
             "responses flown on the scenario's vehicle (docs/review-figures.md).")
    p.add_argument("config", metavar="SCENARIO.toml", help="scenario file")
    p.set_defaults(func=_cmd_review)
    p = _sub(sub, "check", "validate a scenario or sweep file without flying",
             "quadilc check configs/paper.toml",
             "Validate a scenario or sweep file: everything run (or sweep) would refuse is "
             "refused here, with one line naming the key (exit 2).")
    p.add_argument("config", metavar="FILE.toml", help="scenario file, or a sweep file")
    p.set_defaults(func=_cmd_check)
    p = _sub(sub, "compile", "compile the kernels ahead of the first run",
             "quadilc compile",
             "Compile every kernel the paper's experiment flies (feedback and learning) into "
             "the kernel cache, so that the first reproduce or run does not wait for it.")
    p.set_defaults(func=_cmd_compile)
    p = _sub(sub, "plot", "redraw the figures of a results directory", "quadilc plot results")
    p.add_argument("dir", metavar="DIR", help="a results directory written by quadilc")
    p.set_defaults(func=_cmd_plot)
    p = _sub(sub, "report", "write DIR/report.html (self-contained, offline)",
             "quadilc report results")
    p.add_argument("dir", metavar="DIR", help="a results directory written by quadilc")
    p.set_defaults(func=_cmd_report)
    p = _sub(sub, "replay", "re-fly every logged trial with the plant alone",
             "quadilc replay results",
             "Rebuild each logged trial's plant input from the saved scenario and seeds, fly "
             "the plant alone with the logged commands and print the largest deviation from "
             "the logged states (exit 1 above 1e-9 m).")
    p.add_argument("dir", metavar="DIR", help="a results directory written by quadilc")
    p.set_defaults(func=_cmd_replay)
    p = _sub(sub, "analyze", "convergence figures of each learning law",
             "quadilc analyze configs/paper.toml --window 2",
             "Fly trial 1 of each learning controller and print the convergence figures of "
             "its law on the lifted model of that closed loop.")
    p.add_argument("config", metavar="SCENARIO.toml", help="scenario file")
    p.add_argument("--window", type=float, default=2.0, metavar="S",
                   help="seconds of the trial analyzed, from its start (default 2)")
    p.set_defaults(func=_cmd_analyze)
    p = _sub(sub, "sweep", "Monte Carlo sweep on Dask, resumable",
             "quadilc sweep configs/sweep-smoke.toml --out sweep-out",
             "Fly every task of a sweep file (controllers x seeds x disturbances x ...), each "
             "stored as it finishes: rerun the same command to resume a stopped sweep.")
    p.add_argument("sweep", metavar="SWEEP.toml", help="sweep file (see configs/sweep-smoke)")
    p.add_argument("--out", type=_directory_path, required=True, metavar="DIR",
                   help="sweep store (resumed if it holds this sweep)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler (default: a local cluster of 2 workers)")
    p.add_argument("--sequential", action="store_true", help="run in this process, no Dask")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds for --scheduler to answer as a Dask scheduler (default 10)")
    p.add_argument("--worker-timeout", type=float, default=60.0, metavar="S",
                   help="seconds the cluster may have no worker while tasks wait (default 60)")
    p.set_defaults(func=_cmd_sweep)
    # listed here for the overview; its arguments are the benchmark's own
    _sub(sub, "bench", "benchmarks: sim | mpc | step | learning | batch | all",
         "quadilc bench sim --json bench.json")
    return parser


def _directory_path(value: str) -> str:
    """``--out``: a path, not an empty string (which would mean no output at all)."""
    if not value.strip():
        raise argparse.ArgumentTypeError("expected a directory path, got an empty string")
    return value


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv[:1] == ["bench"]:
            return _bench(argv[1:])  # its own parser: ``quadilc bench --help``
        args = build_parser().parse_args(argv)
        _WARMING.clear()
        code = int(args.func(args))
        if code == 0:
            from quadilc._kernel_cache import mark_warm

            for key in _WARMING:
                mark_warm(key)
        return code
    except BrokenPipeError:
        # the reader closed early (``quadilc run ... | head``): nothing to report; what is
        # flushed at exit goes nowhere, and the exit status is a pipe's (128 + SIGPIPE)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (ConfigError, ValueError, OSError) as exc:
        print(f"quadilc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"quadilc: interrupted; {exc}" if str(exc) else "quadilc: interrupted",
              file=sys.stderr)
        return 130


def console() -> int:
    """The ``quadilc`` command: :func:`main`, then an exit that skips the cyclic collector.

    The interpreter's shutdown runs full collections over every object still alive (the kernels'
    dispatchers, the flown results): 0.6 s after ``reproduce``, measured with ``perf``. The
    objects are freed by reference counting all the same; only the traversals are skipped.
    Not done in :func:`main`, which tests and a user's script call in a process that goes on.
    """
    code = main()
    gc.freeze()
    return code

