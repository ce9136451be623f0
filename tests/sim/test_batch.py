import numpy as np
import pytest

from quadilc.disturbances import DrydenGust, MeasurementNoise
from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim import batch
from quadilc.sim.batch import simulate_batch
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

P = QuadrotorParams.paper()
GRID = TimeGrid(duration=1.0, control_period=0.01, plant_substeps=10)
ARRAYS = ("times", "states", "reference", "reference_yaw", "inputs", "applied_inputs",
          "disturbances")


def scenario(bounds=None, grid=GRID):
    return Scenario(P, Lemniscate(), DrydenGust(intensity=1.0, seed=3), grid,
                    noise=MeasurementNoise(std=0.01, seed=7),
                    bounds=SafetyBounds() if bounds is None else bounds)


def reference_run(sc, name, trial):
    ctrl = make_controller(name, sc.reference, P, sc.grid.control_period, sc.grid.duration)
    return run_trial(sc, ctrl, trial)


def assert_same(got, want):
    for name in ARRAYS:
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == b.shape, name
        assert np.array_equal(a, b), name
    assert got.status == want.status
    assert got.trial == want.trial
    assert got.diagnostics == want.diagnostics
    assert got.events == want.events


@pytest.mark.parametrize("name", ["mpc", "pid"])
def test_bit_identical_to_run_trial(name):
    sc = scenario()
    got = simulate_batch(sc, name, P, [0, 3])
    assert [r.trial for r in got] == [0, 3]
    for res in got:
        want = reference_run(sc, name, res.trial)
        assert want.status.ok
        assert want.diagnostics.steps == GRID.steps
        assert_same(res, want)
    # the trials differ (gust and noise are drawn per trial)
    assert not np.array_equal(got[0].states, got[1].states)


@pytest.mark.parametrize("name", ["mpc", "pid"])
@pytest.mark.parametrize("bounds", [SafetyBounds(max_position_error=2e-3),
                                    SafetyBounds(max_tilt=0.01),
                                    SafetyBounds(floor=0.5)])
def test_divergence_truncates_like_run_trial(name, bounds):
    sc = scenario(bounds)
    (got,) = simulate_batch(sc, name, P, [1])
    want = reference_run(sc, name, 1)
    assert not want.status.ok
    assert got.status.kind is want.status.kind
    assert got.status.time == want.status.time
    assert got.status.reason == want.status.reason
    assert_same(got, want)


def test_non_finite_state_keeps_only_finite_samples():
    class Blast:  # an infinite push from t = 0.5 s
        def realize(self, times, trial=0):
            d = np.zeros((len(times), 6))
            d[np.asarray(times) >= 0.5, 0] = np.inf
            return d

    sc = Scenario(P, Lemniscate(), Blast(), GRID)
    (got,) = simulate_batch(sc, "pid", P, [0])
    want = reference_run(sc, "pid", 0)
    assert want.status.kind is ExitKind.DIVERGED and want.status.reason == "non-finite state"
    assert np.all(np.isfinite(got.states))
    assert_same(got, want)


def test_resumes_when_only_the_guard_is_crossed(monkeypatch):
    # a wide guard hands many periods to the exact Python check, which lets them fly on
    monkeypatch.setattr(batch, "_POSITION_GUARD", 0.9)
    calls = []
    kernel = batch.fly_cascade

    def counted(*args):
        calls.append(args[0])
        return kernel(*args)

    monkeypatch.setattr(batch, "fly_cascade", counted)
    sc = scenario(SafetyBounds(max_position_error=0.01))
    (got,) = simulate_batch(sc, "mpc", P, [2])
    want = reference_run(sc, "mpc", 2)
    assert len(calls) > 2 and calls == sorted(calls)
    assert_same(got, want)


@pytest.mark.parametrize("start_method", [None, "spawn"])
def test_workers_match_serial(start_method):
    sc = scenario(grid=TimeGrid(duration=0.5, control_period=0.01, plant_substeps=10))
    trials = [4, 0, 2, 1, 3]
    serial = simulate_batch(sc, "mpc", P, trials, workers=1)
    parallel = simulate_batch(sc, "mpc", P, trials, workers=2, start_method=start_method)
    assert [r.trial for r in parallel] == trials
    for a, b in zip(parallel, serial, strict=True):
        assert_same(a, b)


def test_rejects_bad_arguments():
    sc = scenario()
    with pytest.raises(ValueError, match="feedback"):
        simulate_batch(sc, "mpc-ilc", P, [0])
    with pytest.raises(ValueError, match="workers"):
        simulate_batch(sc, "mpc", P, [0], workers=0)
    assert simulate_batch(sc, "mpc", P, []) == []
