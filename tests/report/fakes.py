"""Small synthetic experiment results (no flight) for the report tests."""

import numpy as np

from quadilc.control.base import ControlDiagnostics
from quadilc.results import ControllerRun, ExperimentResult
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult


def trial(j, steps=6, kind=ExitKind.COMPLETED, seed=0):
    rng = np.random.default_rng([seed, j])
    status = ExitStatus(kind) if kind is ExitKind.COMPLETED else ExitStatus(kind, 0.05, "why")
    return TrialResult(
        times=np.arange(steps + 1) * 0.01, states=rng.normal(size=(steps + 1, 12)),
        reference=rng.normal(size=(steps + 1, 3)), reference_yaw=rng.normal(size=steps + 1),
        inputs=rng.normal(size=(steps, 4)), applied_inputs=rng.normal(size=(steps, 4)),
        disturbances=rng.normal(size=(steps, 6)), status=status, trial=j,
        diagnostics=ControlDiagnostics(steps=steps, qp_failures=j, saturated_steps=2,
                                       rolled_back=bool(j), learning_gain=0.5,
                                       repeating_error=0.25 if j else None),
        events=(f"event {j}",))


def fake(names=("pid", "mpc-ilc"), trials=2, seed=0):
    runs = {n: ControllerRun(n, [trial(j, seed=seed) for j in range(trials)], 1.5)
            for n in names}
    return ExperimentResult("fake", {"grid": {"duration": 0.06}}, trials, 3, runs)
