"""prepare() computes what every trial shares once per scenario and realizes what does not
vary from trial to trial once per grid: the trials it prepares are still each trial's own."""

from dataclasses import dataclass

import numpy as np

from quadilc.disturbances import DrydenGust, PaperDisturbance, Sum
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, prepare
from quadilc.sim.sensing import TrialVariation

P = QuadrotorParams.paper()
GRID = TimeGrid(duration=1.0, control_period=0.01, plant_substeps=10)
PAPER = PaperDisturbance(gains=(0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011))


def same_bits(a, b):
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_each_trial_gets_its_own_realization_bit_for_bit():
    gust = DrydenGust(intensity=1.0, seed=3)
    variation = TrialVariation(start_offset=0.3, seed=2)
    for disturbance in (PAPER, Sum((PAPER, gust)), Sum((gust, PAPER)), gust):
        sc = Scenario(P, Lemniscate(), disturbance, GRID, variation=variation)
        got = [prepare(sc, j).data.disturbance for j in (0, 1, 0)]
        want = [disturbance.realize(GRID.half_step_times + variation.realize(j)[1], j)
                for j in (0, 1, 0)]
        for g, w in zip(got, want, strict=True):
            assert same_bits(g, w)
        assert not np.array_equal(got[0], got[1])  # the clock offset (and gust) differ
        assert got[0] is not got[2]


def test_what_trials_share_is_not_shared_between_their_arrays():
    sc = Scenario(P, Lemniscate(), PAPER, GRID)
    first = prepare(sc, 0)
    want = [a.copy() for a in inputs(prepare(sc, 0))]
    for arr in inputs(first):
        arr[...] = 7  # a caller scribbling over one trial's inputs
    for a, b in zip(inputs(prepare(sc, 0)), want, strict=True):
        assert same_bits(a, b)


def inputs(prep):
    return (prep.data.disturbance, prep.data.reference, prep.reference_yaw, prep.state0,
            *prep.data.actuation, prep.data.sensor.mode)


@dataclass(frozen=True)
class Counting:
    """A user's disturbance that counts its realizations (per instance, by a list)."""

    calls: list
    varies: bool

    def __hash__(self) -> int:
        return hash(self.varies)

    @property
    def varies_by_trial(self) -> bool:
        return self.varies

    def realize(self, times, trial=0):
        self.calls.append(trial)
        return np.outer(np.sin(times), np.ones(6)) * (1 + trial if self.varies else 1)


def test_a_disturbance_is_realized_once_per_grid_only_when_it_says_it_does_not_vary():
    for varies, want_calls in ((True, 3), (False, 1)):
        calls: list = []
        sc = Scenario(P, Lemniscate(), Counting(calls, varies), GRID)
        d = [prepare(sc, j).data.disturbance for j in (0, 1, 2)]
        assert len(calls) == want_calls
        assert np.array_equal(d[0], d[1]) is (not varies)
