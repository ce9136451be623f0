import numpy as np
import pytest

from quadilc.disturbances import DrydenGust, MeasurementNoise
from quadilc.experiments.registry import ControllerFactory, make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.batch import BatchJob, simulate_batch
from quadilc.sim.faults import MeasurementDropout, RotorLoss
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

P = QuadrotorParams.paper()
GRID = TimeGrid(duration=1.0, control_period=0.01, plant_substeps=10)
ARRAYS = ("times", "states", "reference", "reference_yaw", "inputs", "applied_inputs",
          "disturbances", "measurements", "rotor_states", "plant_states")


def scenario(bounds=None, grid=GRID, faults=()):
    return Scenario(P, Lemniscate(), DrydenGust(intensity=1.0, seed=3), grid,
                    noise=MeasurementNoise(std=0.01, seed=7),
                    bounds=SafetyBounds() if bounds is None else bounds, faults=faults)


def factory(sc, name):
    return ControllerFactory(name, sc.reference, P, sc.grid.control_period, sc.grid.duration)


def assert_same(got, want):
    for name in ARRAYS:
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == b.shape, name
        assert np.array_equal(a, b, equal_nan=True), name
    assert got.status == want.status
    assert got.trial == want.trial
    assert got.diagnostics == want.diagnostics
    assert got.events == want.events


@pytest.mark.parametrize("name", ["mpc", "pid"])
def test_feedback_jobs_are_bit_identical_to_run_trial(name):
    sc = scenario()
    (got,) = simulate_batch([BatchJob(sc, factory(sc, name), (0, 3))])
    assert [r.trial for r in got] == [0, 3]
    ctl = make_controller(name, sc.reference, P, duration=1.0)
    for res in got:
        want = run_trial(sc, ctl, res.trial)
        assert want.status.ok and want.diagnostics.steps == GRID.steps
        assert_same(res, want)
    # the trials differ (gust and noise are drawn per trial)
    assert not np.array_equal(got[0].states, got[1].states)


def test_a_learning_controller_learns_trial_after_trial_in_a_job():
    sc = scenario()
    (got,) = simulate_batch([BatchJob(sc, factory(sc, "mpc-ilc"), (0, 1, 2))])
    ctl = make_controller("mpc-ilc", sc.reference, P, duration=1.0)
    want = [run_trial(sc, ctl, j) for j in range(3)]
    for a, b in zip(got, want, strict=True):
        assert_same(a, b)
    assert not np.array_equal(got[1].inputs, got[0].inputs)  # it learned in between


def test_faults_fly_in_batch_as_in_run_trial():
    faults = (RotorLoss(rotor=1, start=0.3, efficiency=0.7),
              MeasurementDropout(start=0.5, end=0.6, mode="nan"))
    sc = scenario(faults=faults)
    (got,) = simulate_batch([BatchJob(sc, factory(sc, "mpc"), (2,))])
    want = run_trial(sc, make_controller("mpc", sc.reference, P, duration=1.0), 2)
    assert want.diagnostics.nonfinite_measurements == 10
    assert_same(got[0], want)


@pytest.mark.parametrize("bounds", [SafetyBounds(max_position_error=2e-3),
                                    SafetyBounds(max_tilt=0.01), SafetyBounds(floor=0.5)])
def test_divergence_truncates_like_run_trial(bounds):
    sc = scenario(bounds)
    (got,) = simulate_batch([BatchJob(sc, factory(sc, "mpc"), (1,))])
    want = run_trial(sc, make_controller("mpc", sc.reference, P, duration=1.0), 1)
    assert not want.status.ok
    assert want.status.kind in (ExitKind.DIVERGED, ExitKind.CRASHED)
    assert_same(got[0], want)


@pytest.mark.parametrize("pool,start_method", [(None, None), ("processes", None),
                                               (None, "spawn")])
def test_workers_match_serial(pool, start_method):
    sc = scenario(grid=TimeGrid(duration=0.5, control_period=0.01, plant_substeps=10))
    jobs = [BatchJob(sc, factory(sc, "mpc"), (t,)) for t in (4, 0, 2)]
    jobs.append(BatchJob(sc, factory(sc, "mpc-ilc"), (0, 1)))
    serial = simulate_batch(jobs, workers=1)
    parallel = simulate_batch(jobs, workers=2, pool=pool, start_method=start_method)
    assert [[r.trial for r in rs] for rs in parallel] == [[4], [0], [2], [0, 1]]
    for a, b in zip(parallel, serial, strict=True):
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)


def test_rejects_bad_arguments():
    sc = scenario()
    with pytest.raises(ValueError, match="workers"):
        simulate_batch([BatchJob(sc, factory(sc, "mpc"), (0,))], workers=0)
    with pytest.raises(ValueError, match="pool"):
        simulate_batch([BatchJob(sc, factory(sc, "mpc"), (0,))] * 2, workers=2, pool="gpu")
    with pytest.raises(ValueError, match="trials"):
        BatchJob(sc, factory(sc, "mpc"), (-1,))
    assert simulate_batch([]) == []


def test_a_batch_thread_linearizes_on_itself_alone():
    from concurrent.futures import ThreadPoolExecutor

    from quadilc.learning import lifted
    from quadilc.sim import batch

    assert lifted._threads() >= 1
    with ThreadPoolExecutor(1, initializer=batch._mark_worker) as ex:
        assert ex.submit(lifted._threads).result() == 1
    with ThreadPoolExecutor(1) as ex:  # a user's own thread is not a batch worker
        assert ex.submit(lifted._threads).result() == lifted._threads()
