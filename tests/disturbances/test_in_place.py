"""The in-place realizations (``add_to``) give exactly the samples of the formulas they
replace: a sum adds each part's samples in turn, the gust is the exact AR(1) discretization."""

import math

import numpy as np
import pytest

from quadilc.disturbances import (
    Constant,
    DrydenGust,
    PaperDisturbance,
    Scaled,
    Sinusoid,
    Step,
    Sum,
    Zero,
)
from quadilc.disturbances.base import make_rng, varies_by_trial

UNIFORM = np.arange(4001) * 5e-4
JITTERED = np.sort(np.random.default_rng(1).uniform(0.0, 2.0, 3001))


def same_bits(a, b):
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def gust_by_formula(g, t, trial):
    """The module docstring's discretization, written out sample by sample in numpy."""
    n = t.size
    normals = make_rng(g.seed, trial, g.repeat).standard_normal((n, 3))
    dt = np.diff(t)
    if np.ptp(dt) <= 1e-9 * dt.max():
        dt = np.full(dt.size, (t[-1] - t[0]) / dt.size)
    a = np.exp(-dt / g.time_constant)
    b = g.intensity * np.sqrt(-np.expm1(-2.0 * dt / g.time_constant))
    w = np.empty((n, 3))
    w[0] = g.intensity * normals[0]
    for k in range(n - 1):
        w[k + 1] = a[k] * w[k] + b[k] * normals[k + 1]
    out = np.zeros((n, 6))
    out[:, :3] = -g.drag * (w + np.asarray(g.mean_wind))
    return w, out


GUSTS = [DrydenGust(intensity=1.0, seed=1), DrydenGust(intensity=0.3, seed=2, repeat=True),
         DrydenGust(intensity=0.5, seed=4, drag=0.4, mean_wind=(1.0, -2.0, 0.5)),
         DrydenGust(intensity=0.5, seed=6, drag=0.0),
         DrydenGust(intensity=0.0, seed=5, mean_wind=(0.0, 1.0, 0.0))]


@pytest.mark.parametrize("gust", GUSTS)
@pytest.mark.parametrize("t", [UNIFORM, JITTERED], ids=["uniform", "jittered"])
def test_the_gust_is_the_exact_discretization_bit_for_bit(gust, t):
    w, d = gust_by_formula(gust, t, 3)
    assert same_bits(gust.wind(t, 3), w)
    assert same_bits(gust.realize(t, 3), d)


PARTS = [PaperDisturbance(gains=(0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011)),
         PaperDisturbance(gains=(0.0, 1.0, -1.0, 0.0, 2.0, 0.0), frequency=0.7),
         *GUSTS, Sinusoid(amplitude=(1, 2, 3, 0, 0, 0.1), frequency=0.3, phase=0.2),
         Step(time=0.5, value=(1, 0, 0, 0, 0, -1)), Constant(value=(0, 0, -0.5, 0, 0, 0)),
         Scaled(PaperDisturbance(), 0.1), Zero(), Sum((PaperDisturbance(), GUSTS[0]))]


@pytest.mark.parametrize("t", [UNIFORM, JITTERED], ids=["uniform", "jittered"])
def test_a_sum_adds_each_part_s_realization_in_turn_bit_for_bit(t):
    for order in (PARTS, PARTS[::-1]):
        want = np.zeros((t.size, 6))
        for part in order:
            want += part.realize(t, 2)
        assert same_bits(Sum(tuple(order)).realize(t, 2), want)


@pytest.mark.parametrize("part", PARTS[:6], ids=lambda p: type(p).__name__)
def test_add_to_adds_to_what_the_array_holds(part):
    start = np.random.default_rng(0).normal(size=(UNIFORM.size, 6))
    out = start.copy()
    part.add_to(UNIFORM, 1, out)
    assert same_bits(out, start + part.realize(UNIFORM, 1))


def test_which_models_vary_from_trial_to_trial():
    paper, gust = PaperDisturbance(), DrydenGust(intensity=1.0, seed=1)
    assert not any(map(varies_by_trial, (paper, Zero(), Constant(value=(1,) * 6),
                                         Step(time=1.0, value=(1,) * 6),
                                         Sinusoid(amplitude=(1,) * 6, frequency=1.0),
                                         Scaled(paper, 2.0), Sum((paper, Zero())),
                                         DrydenGust(intensity=1.0, seed=1, repeat=True))))
    assert all(map(varies_by_trial, (gust, Sum((paper, gust)), Scaled(gust, 0.5))))

    class Custom:  # says nothing: taken to vary
        def realize(self, times, trial=0):
            return np.full((len(times), 6), math.pi * trial)

    assert varies_by_trial(Custom())
