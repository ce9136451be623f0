"""Many trials at once: independent runs of a controller, flown on worker processes.

A :class:`BatchJob` is one controller flying a sequence of trials of one scenario, trial
after trial, exactly as :func:`~quadilc.sim.runner.run_trial` flies them (a learning
controller learns between them). :func:`simulate_batch` flies many jobs, e.g. the same
learning controller under many disturbance seeds, or a feedback controller over many
trial indices, in this process or on a pool of worker processes. Every trial goes through
the one compiled closed-loop period (:mod:`quadilc.sim.loop`), so each result is
bit-identical to ``run_trial``'s, faults and all.

Controllers hold mutable work arrays, so a controller flies one trial at a time; each job
builds its own controller, so jobs fly side by side. By default they do on threads of this
process: the compiled trial (:func:`quadilc.sim.loop.fly`) runs without the GIL, so threads
share the machine's cores with nothing to start, pickle or collect (process pools paid about
a quarter of the serial CPU time again for that). ``pool="processes"`` flies them on worker
processes instead (e.g. for Python controllers, whose ``compute`` holds the GIL).
"""

from __future__ import annotations

import gc
import multiprocessing
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from quadilc.control.base import CompiledController, Controller
from quadilc.sim import loop
from quadilc.sim.result import TrialResult
from quadilc.sim.runner import Scenario, prepare, run_trial

__all__ = ["BatchJob", "simulate_batch"]


@dataclass(frozen=True)
class BatchJob:
    """One controller flying ``trials`` (indices, in order) of ``scenario``.

    Attributes:
        scenario: the flight; must be picklable for worker processes (the library's are).
        controller: a picklable callable returning a fresh controller for the scenario
            (e.g. :class:`quadilc.experiments.registry.ControllerFactory`).
        trials: trial indices flown in order by that one controller (each sees
            ``disturbance.realize(..., trial)`` and ``noise.sample(..., trial)``).
    """

    scenario: Scenario
    controller: Callable[[], Controller]
    trials: tuple[int, ...]

    def __post_init__(self) -> None:
        trials = tuple(self.trials)
        for t in trials:
            if isinstance(t, bool) or not isinstance(t, int) or t < 0:
                raise ValueError(f"trials: expected non-negative integers, got {t!r}")
        object.__setattr__(self, "trials", trials)


def fly_job(job: BatchJob) -> list[TrialResult]:
    """The results of one job, in its trial order."""
    controller = job.controller()
    return [run_trial(job.scenario, controller, t) for t in job.trials]


def simulate_batch(jobs: Sequence[BatchJob], workers: int = 1, *, pool: str | None = None,
                   start_method: str | None = None) -> list[list[TrialResult]]:
    """Fly every job; results in ``jobs`` order, each a list in its trials' order.

    Args:
        jobs: what to fly.
        workers: jobs flown at once; 1 flies them one by one in this thread.
        pool: ``"threads"`` (threads of this process; the compiled trial releases the GIL)
            or ``"processes"`` (a ``ProcessPoolExecutor``); None: threads, or processes when
            a ``start_method`` is given.
        start_method: how worker processes start, ``"spawn"``, ``"forkserver"`` or
            ``"fork"`` (None: the platform's default). Everything a worker needs is pickled,
            so every method gives the same results.

    Every way gives the same results, bit for bit (each job builds its own controller).

    Raises:
        ValueError: ``workers`` < 1, or an unknown ``pool``.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    if pool is None:
        pool = "threads" if start_method is None else "processes"
    if pool not in ("threads", "processes"):
        raise ValueError(f"pool: expected 'threads' or 'processes', got {pool!r}")
    todo = list(jobs)
    if not todo:
        return []
    if workers == 1 or len(todo) == 1:
        return [fly_job(j) for j in todo]
    if pool == "threads":
        return _on_threads(todo, min(workers, len(todo)))
    ctx = multiprocessing.get_context(start_method)
    if ctx.get_start_method() == "fork":
        # forked workers inherit the kernels this process has loaded; else each one loads
        # them again from numba's cache (about a second of CPU per worker and kernel)
        _load_kernels(todo[0])
    # objects this process already holds stay out of the workers' garbage collections, whose
    # traversal would otherwise copy every inherited page (fork's copy-on-write)
    gc.freeze()
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as ex:
            return list(ex.map(fly_job, todo))
    finally:
        gc.unfreeze()


def _mark_worker() -> None:
    # a batch thread is one of many: the learning layer's linearization then stays on it
    threading.current_thread().quadilc_batch_worker = True  # type: ignore[attr-defined]


def _on_threads(todo: list[BatchJob], workers: int) -> list[list[TrialResult]]:
    # compile or load the kernels once, here, before the threads need them
    _load_kernels(todo[0])
    with ThreadPoolExecutor(max_workers=workers, initializer=_mark_worker,
                            thread_name_prefix="quadilc-batch") as ex:
        return list(ex.map(fly_job, todo))


def _load_kernels(job: BatchJob) -> None:
    """Compile or load the closed-loop kernels ``job`` flies, by flying zero periods."""
    controller = job.controller()
    if not isinstance(controller, CompiledController):
        return
    prep = prepare(job.scenario, job.trials[0] if job.trials else 0)
    spec = controller.kernel_spec()
    loop.fly(prep.steps, prep.data, spec.bundle, spec.state.copy(),
             np.ascontiguousarray(spec.feedforward, dtype=float), prep.new_state(),
             prep.new_log(spec.state.shape[0]))
