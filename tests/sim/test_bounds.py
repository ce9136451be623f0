"""What ends a trial: a roll alone, a pitch alone, past the tilt bound; the position bounds."""

import numpy as np
import pytest

from quadilc.control.base import ControlDiagnostics
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover
from quadilc.sim.grid import TimeGrid
from quadilc.sim.result import ExitKind
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

P = QuadrotorParams.paper_literal()  # no rotor limits: the moment is applied as commanded


class Schedule:
    name = "schedule"
    control_period = 0.01

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)

    def begin_trial(self):
        pass

    def compute(self, t, state):
        return self.u

    def end_trial(self):
        pass

    @property
    def diagnostics(self):
        return ControlDiagnostics()


def _fly(u, bounds):
    sc = Scenario(params=P, reference=Hover(point=(0, 0, 0)), grid=TimeGrid(2.0, 0.01, 10),
                  bounds=bounds)
    return run_trial(sc, Schedule(u))


@pytest.mark.parametrize("axis", ["roll", "pitch"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_roll_or_a_pitch_alone_past_the_tilt_bound_ends_the_trial(axis, sign):
    u = np.array([P.weight, 0.0, 0.0, 0.0])
    i = 1 if axis == "roll" else 2
    u[i] = sign * 0.2  # spins up about one axis only
    res = _fly(u, SafetyBounds(max_tilt=0.5))
    assert res.status.kind is ExitKind.DIVERGED
    assert "tilt" in res.status.reason
    angle = res.states[:, 2 + i]
    other = res.states[:, 5 - i]
    assert np.all(np.abs(other) < 1e-9)  # the other axis never tilted
    # it ends at the first sample past the bound, not before, not later
    assert np.abs(angle[-1]) > 0.5 and np.all(np.abs(angle[:-1]) <= 0.5)
    assert res.status.time == pytest.approx(res.times[len(angle) - 1])


def test_a_level_hover_within_every_bound_completes():
    res = _fly([P.weight, 0.0, 0.0, 0.0],
               SafetyBounds(max_tilt=0.5, max_position_error=0.1, floor=-0.1, stop_distance=0.05))
    assert res.status.ok


def test_the_stop_distance_stops_a_trial_before_the_divergence_bound():
    u = [P.weight * 1.2, 0.0, 0.0, 0.0]  # climbs away from the hover point
    stopped = _fly(u, SafetyBounds(max_position_error=1.0, stop_distance=0.3))
    assert stopped.status.kind is ExitKind.STOPPED
    assert np.linalg.norm(stopped.states[-1, :3]) > 0.3
    assert np.all(np.linalg.norm(stopped.states[:-1, :3], axis=1) <= 0.3)
    diverged = _fly(u, SafetyBounds(max_position_error=0.3))
    assert diverged.status.kind is ExitKind.DIVERGED and "position" in diverged.status.reason


def test_below_the_floor_is_a_crash():
    res = _fly([0.5 * P.weight, 0.0, 0.0, 0.0], SafetyBounds(floor=-0.2))
    assert res.status.kind is ExitKind.CRASHED
    assert res.states[-1, 2] < -0.2 and np.all(res.states[:-1, 2] >= -0.2)


@pytest.mark.parametrize("point", [(3.0, 0.0, 0.0), (0.0, -2.0, 0.0), (0.0, 0.0, 1.5),
                                   (3.0, -2.0, 1.5)])
def test_the_distance_is_measured_from_the_reference_wherever_it_is(point):
    sc = Scenario(params=P, reference=Hover(point=point), grid=TimeGrid(1.0, 0.01, 10),
                  bounds=SafetyBounds(max_position_error=0.5, stop_distance=0.2))
    res = run_trial(sc, Schedule([P.weight, 0.0, 0.0, 0.0]))  # holds the hover point
    assert res.status.ok, res.status
    # the same hover point, left: each axis alone ends the trial
    for axis in range(3):
        drift = np.zeros(4)
        drift[0] = P.weight * (1.3 if axis == 2 else 1.0)
        if axis < 2:  # a small tilt moves it sideways
            drift[2 - axis] = 0.01 * (1 if axis == 0 else -1)
        moved = run_trial(Scenario(params=P, reference=Hover(point=point),
                                   grid=TimeGrid(3.0, 0.01, 10),
                                   bounds=SafetyBounds(stop_distance=0.2)), Schedule(drift))
        assert moved.status.kind is ExitKind.STOPPED, (axis, moved.status)
