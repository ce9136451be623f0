"""quadilc: quadrotor trajectory tracking with MPC feedback and iterative learning control.

The public face, importable from the top level::

    from quadilc import (Lemniscate, QuadrotorParams, Scenario, TimeGrid, make_controller,
                         run_trial)

    params = QuadrotorParams.paper()
    ctl = make_controller("mpc-ilc", Lemniscate(), params, duration=20.0)
    scenario = Scenario(params, Lemniscate())
    results = [run_trial(scenario, ctl, trial=j) for j in range(5)]

Names are loaded on first use, so ``import quadilc`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from quadilc._kernel_cache import configure as _configure_kernel_cache

__version__ = "0.1.0"

#: Where this source tree's compiled kernels are cached (see :mod:`quadilc._kernel_cache`).
KERNEL_CACHE = _configure_kernel_cache()

_PUBLIC = {
    "Quadrotor": "quadilc.plant.dynamics",
    "QuadrotorParams": "quadilc.plant.params",
    "make_controller": "quadilc.experiments.registry",
    "CONTROLLERS": "quadilc.experiments.registry",
    "Controller": "quadilc.control.base",
    "run_trial": "quadilc.sim.runner",
    "Scenario": "quadilc.sim.runner",
    "SafetyBounds": "quadilc.sim.runner",
    "TimeGrid": "quadilc.sim.grid",
    "TrialResult": "quadilc.sim.result",
    "BatchJob": "quadilc.sim.batch",
    "simulate_batch": "quadilc.sim.batch",
    "load_config": "quadilc.experiments.config",
    "Lemniscate": "quadilc.references",
    "Circle": "quadilc.references",
    "FigureEight": "quadilc.references",
    "Helix": "quadilc.references",
    "Hover": "quadilc.references",
    "Step": "quadilc.references",
    "make_reference": "quadilc.references",
    "PaperDisturbance": "quadilc.disturbances",
    "DrydenGust": "quadilc.disturbances",
    "MeasurementNoise": "quadilc.disturbances",
}

__all__ = [
    "BatchJob",
    "CONTROLLERS",
    "Circle",
    "Controller",
    "DrydenGust",
    "FigureEight",
    "Helix",
    "Hover",
    "KERNEL_CACHE",
    "Lemniscate",
    "MeasurementNoise",
    "PaperDisturbance",
    "Quadrotor",
    "QuadrotorParams",
    "SafetyBounds",
    "Scenario",
    "Step",
    "TimeGrid",
    "TrialResult",
    "__version__",
    "load_config",
    "make_controller",
    "make_reference",
    "run_trial",
    "simulate_batch",
]


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'quadilc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from quadilc.control.base import Controller
    from quadilc.disturbances import DrydenGust, MeasurementNoise, PaperDisturbance
    from quadilc.experiments.config import load_config
    from quadilc.experiments.registry import CONTROLLERS, make_controller
    from quadilc.plant.dynamics import Quadrotor
    from quadilc.plant.params import QuadrotorParams
    from quadilc.references import (
        Circle,
        FigureEight,
        Helix,
        Hover,
        Lemniscate,
        Step,
        make_reference,
    )
    from quadilc.sim.batch import BatchJob, simulate_batch
    from quadilc.sim.grid import TimeGrid
    from quadilc.sim.result import TrialResult
    from quadilc.sim.runner import SafetyBounds, Scenario, run_trial
