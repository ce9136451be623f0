import numpy as np
import pytest

from _contract import ThroughTheContract
from quadilc.control.base import ControlDiagnostics
from quadilc.disturbances import DrydenGust, PaperDisturbance
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover, Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind
from quadilc.sim.runner import Scenario, initial_state, run_trial

P = QuadrotorParams.paper()


class OpenLoop:
    """Plays a fixed input schedule u(t) (a function of time)."""

    name = "open-loop"
    control_period = 0.01

    def __init__(self, schedule):
        self.schedule = schedule
        self.calls = []

    def begin_trial(self):
        self.calls.append("begin")

    def compute(self, t, state):
        return np.asarray(self.schedule(t), dtype=float)

    def end_trial(self):
        self.calls.append("end")

    @property
    def diagnostics(self):
        return ControlDiagnostics()


def hover(t):
    return [P.weight, 0, 0, 0]


def test_hover_holds_for_10_s():
    sc = Scenario(params=P, reference=Hover(point=(0, 0, 1)), grid=TimeGrid(10.0, 0.01, 10))
    ctl = OpenLoop(hover)
    res = run_trial(sc, ctl)
    assert res.status.ok
    assert np.max(np.abs(res.states - res.states[0])) < 1e-12
    assert ctl.calls == ["begin", "end"]
    assert res.times.shape == (1001,) and res.inputs.shape == (1000, 4)


def test_free_fall_distance():
    sc = Scenario(params=QuadrotorParams.paper_literal(), reference=Hover(point=(0, 0, 0)),
                  grid=TimeGrid(1.0, 0.01, 10))
    res = run_trial(sc, OpenLoop(lambda t: [0, 0, 0, 0]))
    assert res.states[-1, 2] == pytest.approx(-0.5 * 9.8, rel=1e-12)


def test_mirror_symmetry():
    # mirroring y -> -y flips roll and yaw: a manoeuvre with (u2, u4) negated is mirrored
    grid = TimeGrid(2.0, 0.01, 10)
    sc = Scenario(params=P, reference=Hover(point=(0, 0, 0)), grid=grid)

    def manoeuvre(sign):
        return lambda t: [P.weight * 1.05, sign * 0.02 * np.sin(3 * t), 0.015 * np.cos(2 * t),
                          sign * 0.002]

    a = run_trial(sc, OpenLoop(manoeuvre(1.0)))
    b = run_trial(sc, OpenLoop(manoeuvre(-1.0)))
    mirror = np.array([1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1])
    assert np.abs(a.states[-1, 1]) > 1e-3  # it did move sideways
    assert np.allclose(b.states, a.states * mirror, atol=1e-12)


def test_initial_state_on_the_reference_is_consistent():
    ref = Lemniscate()
    x0 = initial_state(P, ref, "reference")
    r0 = ref.evaluate(0.0)
    assert np.allclose(x0[:3], r0.position[0]) and np.allclose(x0[6:9], r0.velocity[0])
    assert np.linalg.norm(x0[6:9]) > 3.0  # the lemniscate starts fast
    rest = initial_state(P, ref, "rest")
    assert np.all(rest[6:] == 0) and np.all(rest[3:5] == 0)


def test_divergence_is_reported_with_time_and_no_nan():
    sc = Scenario(params=QuadrotorParams.paper_literal(), reference=Hover(point=(0, 0, 0)),
                  grid=TimeGrid(5.0, 0.01, 10))
    res = run_trial(sc, OpenLoop(lambda t: [7.84, 5.0, 0, 0]))  # spins up in roll
    assert res.status.kind is ExitKind.DIVERGED
    assert 0 < res.status.time < 5.0
    assert np.all(np.isfinite(res.states)) and np.all(np.isfinite(res.rmse()))
    assert len(res.times) == len(res.states) == len(res.inputs) + 1


def test_nonfinite_command_is_a_crash():
    sc = Scenario(params=P, reference=Hover(point=(0, 0, 0)), grid=TimeGrid(1.0, 0.01, 10))
    res = run_trial(sc, OpenLoop(lambda t: [np.nan, 0, 0, 0] if t > 0.5 else hover(t)))
    assert res.status.kind is ExitKind.CRASHED
    assert res.status.time == pytest.approx(0.51)
    assert np.all(np.isfinite(res.states))


def test_seeded_gusts_reproduce_and_differ():
    grid = TimeGrid(2.0, 0.01, 10)

    def fly(seed, trial):
        sc = Scenario(params=P, reference=Hover(point=(0, 0, 0)), grid=grid,
                      disturbance=DrydenGust(intensity=2.0, seed=seed))
        return run_trial(sc, OpenLoop(hover), trial=trial)

    a, b, c = fly(3, 0), fly(3, 0), fly(4, 0)
    assert np.array_equal(a.states, b.states)
    assert not np.allclose(a.states, c.states)
    assert not np.allclose(a.states, fly(3, 1).states)


def test_paper_disturbance_reaches_the_plant():
    sc = Scenario(params=QuadrotorParams.paper_literal(), reference=Hover(point=(0, 0, 0)),
                  grid=TimeGrid(1.0, 0.01, 10),
                  disturbance=PaperDisturbance(gains=(0, 0, 0.5, 0, 0, 0)))
    res = run_trial(sc, OpenLoop(hover))
    assert res.status.ok
    assert res.disturbances[0, 2] == pytest.approx(5.0)
    # z(1) = -(1/m) ∫(1-s) d(s) ds = -0.5 (5 + 20/(2π)) / m
    assert res.states[-1, 2] == pytest.approx(-0.5 * (5 + 20 / (2 * np.pi)) / 0.8, rel=1e-9)


@pytest.mark.parametrize("kwargs,field", [({"duration": 1.005, "control_period": 0.01}, "duration"),
                                          ({"control_period": 0.0}, "control_period"),
                                          ({"plant_substeps": 0}, "plant_substeps"),
                                          ({"duration": float("nan")}, "duration")])
def test_bad_grids_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TimeGrid(**kwargs)


def test_compiled_and_python_paths_fly_bit_identically():
    from quadilc.control.base import CompiledController
    from quadilc.disturbances import DrydenGust, MeasurementNoise
    from quadilc.experiments.registry import make_controller
    from quadilc.references import Lemniscate
    from quadilc.sim.faults import MeasurementDropout, RotorLoss

    p = QuadrotorParams.paper()
    sc = Scenario(p, Lemniscate(), DrydenGust(intensity=1.0, seed=3), TimeGrid(2.0, 0.01, 10),
                  noise=MeasurementNoise(std=0.01, seed=7),
                  faults=(RotorLoss(rotor=0, start=0.5, efficiency=0.8),
                          MeasurementDropout(start=1.0, end=1.1, mode="hold")))
    compiled = make_controller("mpc-ilc", sc.reference, p, duration=2.0)
    python = ThroughTheContract(make_controller("mpc-ilc", sc.reference, p, duration=2.0))
    assert isinstance(compiled, CompiledController)
    assert not isinstance(python, CompiledController)
    for j in range(3):  # learning in between: the learned feedforward must match too
        a, b = run_trial(sc, compiled, j), run_trial(sc, python, j)
        for name in ("states", "inputs", "applied_inputs", "measurements", "rotor_states"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
        assert a.diagnostics == b.diagnostics
    assert np.array_equal(compiled.feedforward, python.inner.feedforward)
    assert np.abs(compiled.feedforward).max() > 0


@pytest.mark.parametrize("case", ["latency", "autopilot"])
def test_the_compiled_loop_flies_every_command_segment_as_the_python_loop(case):
    # fly() writes out the calls of sense_period/actuate_period (sim/loop.py): under a
    # jittered latency a period holds two commands, each flown as its own segment, and an
    # autopilot takes another path from the command to the plant; both ways must agree
    from quadilc.control.base import CompiledController
    from quadilc.experiments.registry import make_controller
    from quadilc.references import Lemniscate
    from quadilc.sim.autopilot import AutopilotSettings
    from quadilc.sim.faults import ActuatorSaturation
    from quadilc.sim.sensing import Latency

    p = QuadrotorParams.paper()
    extra: dict = {"latency": Latency(delay=0.004, jitter=0.005, seed=2),
                   "faults": (ActuatorSaturation(start=0.6, end=0.9, max_rotor_thrust=4.0),)}
    output = "moments"
    if case == "autopilot":
        extra, output = {"autopilot": AutopilotSettings(mode="rates")}, "rates"
    sc = Scenario(p, Lemniscate(), PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 2
                                                    + (0.00011,)),
                  TimeGrid(1.5, 0.01, 10), **extra)
    compiled = make_controller("mpc", sc.reference, p, duration=1.5, output=output)
    python = ThroughTheContract(make_controller("mpc", sc.reference, p, duration=1.5,
                                                 output=output))
    assert isinstance(compiled, CompiledController)
    a, b = run_trial(sc, compiled, 1), run_trial(sc, python, 1)
    assert a.status.ok and b.status.ok
    for name in ("states", "inputs", "applied_inputs", "measurements", "rotor_states"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize(("built", "message"), [
    ({"reference": Hover()}, "was built for Hover"),
    ({"control_period": 0.005}, "runs at 0.005 s"),
    ({"duration": 1.0}, "was built for 1 s trials"),
])
def test_a_controller_built_for_another_flight_is_refused_before_flying(built, message):
    from quadilc.experiments.registry import make_controller

    spec = {"reference": Lemniscate(), "control_period": 0.01, "duration": 2.0, **built}
    ctl = make_controller("mpc", spec["reference"], QuadrotorParams.paper(),
                          spec["control_period"], spec["duration"])
    sc = Scenario(QuadrotorParams.paper(), Lemniscate(), PaperDisturbance(),
                  TimeGrid(2.0, 0.01, 10))
    with pytest.raises(ValueError, match=message):
        run_trial(sc, ctl)
