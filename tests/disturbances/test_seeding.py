"""Each (seed, trial) pair is its own random stream; the same pair is always the same."""

import itertools

import numpy as np
import pytest

from quadilc.disturbances import DrydenGust, MeasurementNoise
from quadilc.disturbances.base import make_rng

T = np.arange(300) * 0.01
PAIRS = list(itertools.product(range(5), range(5)))  # includes (3, 1) and (4, 0), (0, 4), (4, 0)


def _streams(draw):
    return {pair: draw(*pair) for pair in PAIRS}


def _all_distinct(streams):
    for (pa, a), (pb, b) in itertools.combinations(streams.items(), 2):
        assert not np.allclose(a, b), (pa, pb)


@pytest.mark.parametrize("source", ["gust", "noise", "rng"])
def test_distinct_seed_trial_pairs_give_distinct_streams_and_equal_pairs_equal_ones(source):
    def draw(seed, trial):
        if source == "gust":
            return DrydenGust(intensity=1.0, seed=seed).realize(T, trial)
        if source == "noise":
            return MeasurementNoise(std=0.01, seed=seed).sample(len(T), trial)
        return make_rng(seed, trial, False).standard_normal(50)

    streams = _streams(draw)
    _all_distinct(streams)
    for pair in [(0, 0), (3, 1), (4, 0)]:
        assert np.array_equal(streams[pair], draw(*pair))


def test_repeat_gives_every_trial_the_seed_s_stream():
    gust = DrydenGust(intensity=1.0, seed=3, repeat=True)
    first = gust.realize(T, 0)
    assert all(np.array_equal(first, gust.realize(T, j)) for j in range(1, 4))
    assert not np.allclose(first, DrydenGust(intensity=1.0, seed=4, repeat=True).realize(T, 0))
    # repeating is a choice: without it the trials differ
    assert not np.allclose(first, DrydenGust(intensity=1.0, seed=3).realize(T, 1))

