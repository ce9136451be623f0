"""The split clock memory (``ClockSettings(memory="split")``, learning/clock.py): a learning
step taken at one trial's offset is shared between the part every offset reads (A) and the
part linear in the offset (C), so a feedforward whose need changes with the offset is
learned for every offset, where one memory only ever fits the last trial's."""

import numpy as np
import pytest

from quadilc.learning.clock import ClockSettings, split_step


def test_the_read_out_at_the_trials_offset_moves_by_the_whole_step():
    rng = np.random.default_rng(0)
    seen = rng.uniform(-1, 1, 6)
    for sigma in (-0.9, 0.0, 0.3, 1.0):
        w_a, w_c = split_step(seen, sigma)
        assert w_a + sigma * w_c == pytest.approx(1.0)
    # the first step (sigma 0 by the common clock's definition) goes to A alone
    assert split_step(np.array([]), 0.0) == pytest.approx((1.0, 0.0))
    # offsets that never differed tell nothing: a step at their common value stays in A
    w_a, w_c = split_step(np.full(5, 0.4), 0.4)
    assert abs(w_c) < 0.1 and w_a == pytest.approx(1.0, abs=0.05)


def _learn(split: bool, trials: int, seed: int) -> tuple[float, float]:
    """A synthetic learner: trial j at offset σ_j needs the feedforward A*(k) + σ_j C*(k)
    (a part common to every trial, e.g. the reference's, and one whose amplitude the
    offset sets, e.g. a start transient or a shifted disturbance's first order), and each
    step is the full one toward it at that trial's σ (an exact model). Returns the RMS miss
    of the read-out over fresh offsets, and that of the last trial's."""
    rng = np.random.default_rng(seed)
    k = np.arange(400) * 0.01
    a_star = np.stack([np.sin(2 * np.pi * 0.3 * k), 0.2 * np.cos(2 * np.pi * 0.7 * k)], 1)
    c_star = np.stack([np.exp(-k / 0.4), -0.5 * np.exp(-k / 0.6) * np.sin(4 * k)], 1)
    a, c = np.zeros_like(a_star), np.zeros_like(c_star)
    seen: list[float] = []
    for j in range(trials):
        sigma = 0.0 if j == 0 else float(rng.uniform(-1, 1))
        read = a + sigma * c if split else a
        step = a_star + sigma * c_star - read
        if split:
            w_a, w_c = split_step(np.array(seen), sigma)
            a, c = a + w_a * step, c + w_c * step
        else:
            a = a + step
        seen.append(sigma)
    fresh = rng.uniform(-1, 1, 20)
    miss = [np.sqrt(np.mean((a + s * c - a_star - s * c_star) ** 2)) for s in fresh]
    return float(np.mean(miss)), float(np.sqrt(np.mean(c_star ** 2)))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_need_that_changes_with_the_offset_is_learned_for_every_offset(seed):
    split_miss, scale = _learn(True, 12, seed)
    one_miss, _ = _learn(False, 12, seed)
    # one memory fits the last trial's offset only: its miss elsewhere is |σ − σ_last| C*
    assert one_miss > 0.2 * scale
    # the split memory has both parts after a dozen offsets: the fresh offsets' need is
    # met to 2 % of the offset-dependent part (the 2 %; exact after two offsets
    # without the prior that keeps C small until offsets differ, about 1e-4 on most draws)
    assert split_miss < 0.02 * scale, (split_miss, one_miss, scale)


def test_a_bad_memory_names_the_field():
    with pytest.raises(ValueError, match="memory"):
        ClockSettings(memory="both")


def test_the_controller_learns_and_keeps_both_parts(tmp_path):
    from test_clock import _Late

    from quadilc.experiments.registry import make_controller
    from quadilc.plant.params import QuadrotorParams
    from quadilc.references import Circle
    from quadilc.sim.grid import TimeGrid
    from quadilc.sim.runner import Scenario, run_trial

    offsets = (0.0, 0.04, -0.03)
    sc = Scenario(params=QuadrotorParams.paper(), reference=Circle(),
                  grid=TimeGrid(4.0, 0.01, 10), initial="trim", disturbance=_Late(offsets))
    ctl = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=4.0)
    ctl.clock = ClockSettings(memory="split")
    for j in range(3):
        run_trial(sc, ctl, trial=j)
    # the offsets differed, so part of what was learned went to C; the trial flown at
    # 0.04 s read A + 0.4 C from its first estimate on
    assert np.any(ctl.slope != 0.0)
    assert ctl._offsets[1] * 0.01 == pytest.approx(0.04, abs=0.002)
    sigma = ctl._sigma(ctl._offsets[2])
    np.testing.assert_allclose(ctl._read_at(ctl._offsets[2]),
                               np.clip(ctl.feedforward + sigma * ctl.slope,
                                       -ctl._feedforward_bound, ctl._feedforward_bound))
    path = ctl.save(tmp_path / "memory.npz")
    again = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=4.0)
    again.load(path)
    np.testing.assert_array_equal(again.slope, ctl.slope)
    np.testing.assert_array_equal(again.feedforward, ctl.feedforward)
