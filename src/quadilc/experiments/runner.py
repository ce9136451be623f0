"""Fly every controller of an experiment over its trials; only learning memory crosses trials.

Controllers never share state (each is built fresh from the configuration and flies its own
trials in order), so with ``workers > 1`` they fly side by side in forked processes and the
result is the same, bit for bit, as flying them one after the other (docs/architecture.md,
"Flying controllers side by side").
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from quadilc._processes import can_fork
from quadilc.control.base import Controller
from quadilc.experiments.config import ExperimentConfig
from quadilc.learning.controller import LearningController
from quadilc.results import ControllerRun, ExperimentResult
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import run_trial

__all__ = ["ControllerRun", "ExperimentResult", "run_experiment"]  # the types live in results

#: ``progress(controller, trial_result)``, called after each trial.
Progress = Callable[[str, TrialResult], None]


#: ``hook(controller_name, controller)``: before the first trial (e.g. load a saved learning
#: memory) or after the last (e.g. save it).
Hook = Callable[[str, Controller], None]


def run_experiment(config: ExperimentConfig, progress: Progress | None = None,
                   setup: Hook | None = None, finish: Hook | None = None,
                   workers: int = 1, meanwhile: Callable[[], object] | None = None,
                   landed: Callable[[ExperimentResult], object] | None = None,
                   ) -> ExperimentResult:
    """Every controller of ``config`` for ``config.trials`` trials on the same scenario.

    ``progress(controller, trial_result)`` is called after each trial (the trial's index is
    ``trial_result.trial``), ``setup`` before a controller's first trial and ``finish``
    after its last. A learning controller that continues a saved memory numbers its trials
    on from where that memory stopped (so random disturbances draw new realizations).

    ``workers`` > 1 (and fork available): the controllers fly on that many forked processes
    (at most one per controller), the learning controllers handed out first (a learning
    trial adds an update to the flight, so they are the long ones), and ``meanwhile()`` is
    called in this process while they fly (e.g. import what comes after the flight). Then
    ``setup`` and ``finish`` run in the worker that flies the controller (what they keep
    must go to disk, not into this process's memory); ``progress`` runs here, as trials
    land, and ``landed(result)`` as soon as the last one has, while a worker may still be
    in ``finish`` (e.g. saving a learning memory). The result is identical to the serial
    one, with ``runs`` in configuration order. With one worker ``meanwhile`` is called
    before flying and ``landed`` after the last ``finish``. Returns once every ``finish``
    has returned.
    """
    names = list(config.controllers)
    hooks = _Hooks(progress, setup, finish)
    workers = min(workers, len(names))
    if workers > 1 and can_fork():
        flight = _start_forked(config, hooks, workers, meanwhile)
    else:
        if meanwhile is not None:
            meanwhile()
        done = ExperimentResult(config.name, config.raw, config.trials, config.seed)
        for name in names:
            done.runs[name] = _fly_controller(config, name, hooks)
        flight = _Flight(done)
    with flight:
        result = flight.result()
        if landed is not None:
            landed(result)
        flight.wait()
    return result


class _Flight:
    """An experiment's controllers flown in this process (``result`` given), or flying in
    forked workers that report on ``messages``: ("trial", name, TrialResult) as each lands,
    ("flown", name, wall time s) after a controller's last trial, ("done", name, None)
    after its ``finish``, or ("error", name, exception)."""

    def __init__(self, result: ExperimentResult | None, config: ExperimentConfig | None = None,
                 progress: Progress | None = None, procs: list[Any] | None = None,
                 messages: Any = None):
        self._result, self._config, self._progress = result, config, progress
        self._procs, self._messages = procs or [], messages
        names = [] if config is None else list(config.controllers)
        self._trials: dict[str, list[TrialResult]] = {n: [] for n in names}
        self._walls: dict[str, float] = {}
        self._done: set[str] = set() if config is not None else set(names)

    def result(self) -> ExperimentResult:
        """Every controller's trials, once all have landed (``progress`` called meanwhile)."""
        if self._result is None:
            assert self._config is not None
            names = list(self._config.controllers)
            while len(self._walls) < len(names):
                self._receive()
            cfg = self._config
            self._result = ExperimentResult(cfg.name, cfg.raw, cfg.trials, cfg.seed)
            for name in names:
                self._result.runs[name] = ControllerRun(name, self._trials[name],
                                                        self._walls[name])
        return self._result

    def wait(self) -> None:
        """Until every controller's ``finish`` has returned and the workers have ended."""
        self.result()
        if self._config is not None:
            while len(self._done) < len(self._config.controllers):
                self._receive()
        for p in self._procs:
            p.join()
        self.close()

    def _receive(self) -> None:
        try:
            kind, name, value = self._messages.get(timeout=0.2)
        except queue.Empty:
            _check_alive(self._procs)
            return
        if kind == "trial":
            self._trials[name].append(value)
            if self._progress is not None:
                self._progress(name, value)
        elif kind == "flown":
            self._walls[name] = value
        elif kind == "done":
            self._done.add(name)
        else:
            raise value

    def close(self) -> None:
        """Stop the workers still running (nothing more is received from them)."""
        for p in self._procs:
            if p.is_alive():
                p.terminate()
                p.join()
        self._procs = []
        if self._messages is not None:
            self._messages.close()
            self._messages = None

    def __enter__(self) -> _Flight:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class _Hooks:
    """The caller's callbacks around one controller's trials (any may be None)."""

    progress: Progress | None
    setup: Hook | None
    finish: Hook | None


def _fly_controller(config: ExperimentConfig, name: str, hooks: _Hooks,
                    flown: Callable[[ControllerRun], None] | None = None) -> ControllerRun:
    """Controller ``name``'s trials, in order, with the hooks around them; ``flown(run)``
    after the last trial, before ``finish``."""
    ctl = config.controller(name)
    if hooks.setup is not None:
        hooks.setup(name, ctl)
    first = ctl.trials_done if isinstance(ctl, LearningController) else 0
    start = time.perf_counter()
    trials = []
    for j in range(first, first + config.trials):
        trials.append(run_trial(config.scenario, ctl, trial=j))
        if hooks.progress is not None:
            hooks.progress(name, trials[-1])
    run = ControllerRun(name, trials, time.perf_counter() - start)
    if flown is not None:
        flown(run)
    if hooks.finish is not None:
        hooks.finish(name, ctl)
    return run


def _schedule(names: list[str]) -> list[str]:
    """The order controllers are handed to workers: learning ones first (the longest jobs
    first keeps the last worker from starting one late), and within each group one
    controller of each feedback law in turn (:func:`_kernel_family`), else as configured.

    On a cold kernel cache each worker compiles the kernels its controller flies; two
    workers that start on the same feedback law (mpc-ilc and mpc-ilc-paper) compile the
    same kernels side by side, where a worker that starts on another law and comes to the
    first one's later loads them from the cache (docs/architecture.md, "Compile time").
    """
    from quadilc.experiments.registry import LEARNING

    return (_by_family([n for n in names if n in LEARNING])
            + _by_family([n for n in names if n not in LEARNING]))


def _by_family(names: list[str]) -> list[str]:
    """``names`` taking one of each kernel family in turn, families in order of first
    appearance, each family's names in their own order."""
    families: dict[str, list[str]] = {}
    for name in names:
        families.setdefault(_kernel_family(name), []).append(name)
    queues = list(families.values())
    order: list[str] = []
    while queues:
        order.extend(q.pop(0) for q in queues)
        queues = [q for q in queues if q]
    return order


def _kernel_family(name: str) -> str:
    """What decides the compiled kernels controller ``name`` flies: the kinds of its
    feedback law and of that law's loops (the bundle types numba compiles for); the name
    itself for a controller the registry does not describe."""
    from quadilc.experiments.registry import FEEDBACK, LEARNING

    feedback = LEARNING[name].feedback if name in LEARNING else name
    settings = FEEDBACK.get(feedback)
    if settings is None:
        return name
    loops = (getattr(settings, "position", None), getattr(settings, "attitude", None))
    return "/".join(type(x).__name__ for x in (settings, *loops))


def _worker(config: ExperimentConfig, hooks: _Hooks, tasks: Any, out: Any) -> None:
    """A forked worker: fly the controllers named on ``tasks`` until it yields None,
    reporting on ``out`` as :class:`_Flight` reads it."""

    def sent(name: str, trial: TrialResult) -> None:
        out.put(("trial", name, trial))

    mine = _Hooks(sent, hooks.setup, hooks.finish)
    while (name := tasks.get()) is not None:
        try:
            _fly_controller(config, name, mine,
                            lambda run: out.put(("flown", run.name, run.wall_time)))
        except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
            out.put(("error", name, _picklable(exc)))
            return
        out.put(("done", name, None))


def _picklable(exc: BaseException) -> BaseException:
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any exception that does not survive the pipe
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _start_forked(config: ExperimentConfig, hooks: _Hooks, workers: int,
                  meanwhile: Callable[[], object] | None) -> _Flight:
    names = list(config.controllers)
    ctx = multiprocessing.get_context("fork")
    tasks, out = ctx.SimpleQueue(), ctx.Queue()
    for name in _schedule(names):
        tasks.put(name)
    for _ in range(workers):
        tasks.put(None)
    procs = [ctx.Process(target=_worker, args=(config, hooks, tasks, out), daemon=True)
             for _ in range(workers)]
    flight = _Flight(None, config, hooks.progress, procs, out)
    try:
        for p in procs:
            p.start()
        if meanwhile is not None:
            meanwhile()  # after the forks: a thread or import lock held here stays here
    except BaseException:
        flight.close()
        raise
    return flight


def _check_alive(procs: list[Any]) -> None:
    """Raise when a worker ended without saying why (killed, or crashed in a kernel)."""
    for p in procs:
        if p.exitcode not in (None, 0):
            raise RuntimeError(f"a worker flying the controllers ended with exit code "
                               f"{p.exitcode} before its controllers were done")


def _cpu_ticks() -> tuple[float, float, float] | None:
    """(wall s, busy CPU-s of the CPUs this process may run on, this process's CPU-s) now;
    None off Linux. Only those CPUs count: in a container the file lists the host's."""
    try:
        mine = {f"cpu{i}" for i in os.sched_getaffinity(0)}
        with open("/proc/stat") as f:
            rows = [line.split() for line in f if line.startswith("cpu")]
        # user nice system idle iowait irq softirq steal ...: idle and iowait are not busy
        ticks = sum(sum(map(int, r[1:9])) - int(r[4]) - int(r[5]) for r in rows if r[0] in mine)
    except (OSError, ValueError, AttributeError, IndexError):
        return None
    own = os.times()
    return time.monotonic(), ticks / os.sysconf("SC_CLK_TCK"), own.user + own.system


_SINCE_IMPORT = _cpu_ticks()


def default_workers(since: tuple[float, float, float] | None = None) -> int:
    """Workers for flying side by side: the CPUs this process may run on that other work
    is not using, at least 1.

    Other work is the CPU the whole machine was busy with since ``since`` (a
    :func:`_cpu_ticks` reading; by default the one taken when this module was imported,
    sampled for at least 0.25 s) less this process's own, so a quadilc run that just ended
    does not count as it would in the 1-minute load average (the fallback off Linux).

    On a loaded machine extra processes only add their own start-up (forks, kernels loaded
    once per worker, about half a second of CPU for the paper's experiment) to a CPU share
    that does not grow, so a machine with no idle CPU flies serially.
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    since = _SINCE_IMPORT if since is None else since
    now = _cpu_ticks()
    if since is not None and now is not None:
        if now[0] - since[0] < 0.25:
            time.sleep(0.25 - (now[0] - since[0]))
            now = _cpu_ticks()
        assert now is not None
        busy = max(0.0, (now[1] - since[1]) - (now[2] - since[2])) / (now[0] - since[0])
    else:
        try:
            busy = os.getloadavg()[0]
        except OSError:  # not available: assume idle
            busy = 0.0
    return max(1, min(cpus, round(cpus - busy)))
