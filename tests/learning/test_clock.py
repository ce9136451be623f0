"""The clock-offset estimate (learning/clock.py): recovers a known offset of a repeating
signal, says "no shift" where there is no clock to read, and the learning controller never
reads the simulator's offset."""

import numpy as np
import pytest

from quadilc.learning.clock import ClockSettings, estimate_offset, schedule, shifted

T = 0.01
SETTINGS = ClockSettings()
LAGS = 10  # 0.1 s at 10 ms


def _profile(times, phase=0.0):
    # a repeating disturbance that is not the paper's: two tones on three channels
    w = 2 * np.pi * np.array([0.7, 1.9])
    return np.stack([0.3 + np.sin(w[0] * times + phase),
                     0.5 * np.cos(w[1] * times),
                     np.sin(w[0] * times) * np.cos(w[1] * times)], axis=1)


@pytest.mark.parametrize("offset", [-0.073, -0.0314, 0.0126, 0.058])
@pytest.mark.parametrize("window", [0.1, 0.5, 3.0])
def test_recovers_a_known_offset_from_a_short_noisy_window(offset, window):
    rng = np.random.default_rng(3)
    t = np.arange(2000) * T
    profile = _profile(t)
    k = int(window / T)
    signal = _profile(t[:k] + offset) + 0.01 * rng.standard_normal((k, 3))
    est = estimate_offset(signal, profile, LAGS, SETTINGS)
    assert est.confident
    assert est.shift * T == pytest.approx(offset, abs=0.002)  # 2 ms, a fifth of a period


def test_no_shift_where_there_is_no_clock():
    rng = np.random.default_rng(4)
    t = np.arange(2000) * T
    # nothing acts: only noise, profile and trial alike
    quiet = estimate_offset(0.01 * rng.standard_normal((500, 3)),
                            0.01 * rng.standard_normal((2000, 3)), LAGS, SETTINGS)
    # a disturbance that does not repeat (another realization of a random process)
    walk = np.cumsum(rng.standard_normal((2000, 3)), axis=0) * 0.05
    other = np.cumsum(rng.standard_normal((500, 3)), axis=0) * 0.05
    gust = estimate_offset(other, walk, LAGS, SETTINGS)
    # a disturbance that repeats on the trial's own clock
    same = estimate_offset(_profile(t[:500]) + 1e-4 * rng.standard_normal((500, 3)),
                           _profile(t), LAGS, SETTINGS)
    # an offset beyond the range searched (not read as the edge of it)
    far = estimate_offset(_profile(t[:500] + 0.3), _profile(t), LAGS, SETTINGS)
    for est in (quiet, gust, same, far):
        assert est.shift == 0.0 and not est.confident, est


def test_shifted_reads_later_and_is_exact_at_zero():
    x = np.arange(10.0)[:, None] * np.array([[1.0, -2.0]])
    np.testing.assert_allclose(shifted(x, 0.5)[:-1], x[:-1] + np.array([[0.5, -1.0]]))
    assert np.array_equal(shifted(x, 0.0), x)
    assert schedule(ClockSettings(first=0.05, window=1.0), T, 300) == (5, 10, 20, 40, 80,
                                                                      160, 260)


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="explained"):
        ClockSettings(explained=1.5)
    with pytest.raises(ValueError, match="max_offset"):
        ClockSettings(max_offset=-0.1)


@pytest.mark.parametrize("explained", [-0.5, 0.0, 1.0, 1.5])
def test_an_explained_share_outside_zero_to_one_is_refused(explained):
    """``explained`` is a share of a miss that the best shift removes: both ends of (0, 1)
    are open, and a negative share is refused as one above 1 is (a negative one would let a
    shift that explains nothing, or makes the match worse, count as confident)."""
    with pytest.raises(ValueError, match="explained"):
        ClockSettings(explained=explained)
    assert ClockSettings(explained=0.01).explained == 0.01


from dataclasses import dataclass  # noqa: E402

from quadilc.disturbances import PaperDisturbance  # noqa: E402
from quadilc.experiments.registry import make_controller  # noqa: E402
from quadilc.plant.params import QuadrotorParams  # noqa: E402
from quadilc.references import Circle  # noqa: E402
from quadilc.sim.grid import TimeGrid  # noqa: E402
from quadilc.sim.runner import Scenario, run_trial  # noqa: E402
from quadilc.sim.sensing import TrialVariation  # noqa: E402

PAPER = PaperDisturbance(gains=(0.027, 0.027, 0.027, 0.0019, 0.0019, 0.00011))


@dataclass(frozen=True)
class _Late:
    """The paper's disturbance on a clock ``offset`` s ahead, per trial: an offset the
    simulator does not know of (no TrialVariation records it)."""

    offsets: tuple[float, ...]
    varies_by_trial = True

    def realize(self, times, trial=0):
        return PAPER.realize(np.asarray(times) + self.offsets[trial], trial)


def _flights(scenario, trials):
    p, ref = QuadrotorParams.paper(), Circle()
    ctl = make_controller("mpc-ilc", ref, p, duration=scenario.grid.duration)
    ctl.clock = ClockSettings()
    flown = []
    for j in range(trials):
        r = run_trial(scenario, ctl, trial=j)
        flown.append((r.states.copy(), ctl.offset_estimate))
    return flown


def test_the_controller_reads_the_offset_from_the_flight_not_the_simulator():
    offsets = (0.0, 0.04, -0.03)
    base = Scenario(params=QuadrotorParams.paper(), reference=Circle(),
                    grid=TimeGrid(4.0, 0.01, 10), initial="trim")
    # the same flights, the offset once drawn by the simulator's TrialVariation, once
    # hidden in the disturbance itself
    variation = TrialVariation(start_offset=0.05, seed=7)
    drawn = tuple(variation.realize(j)[1] for j in range(3))
    recorded = _flights(Scenario(**{**base.__dict__, "disturbance": PAPER,
                                    "variation": variation}), 3)
    hidden = _flights(Scenario(**{**base.__dict__, "disturbance": _Late(drawn)}), 3)
    for (xa, ea), (xb, eb) in zip(recorded, hidden, strict=True):
        assert np.array_equal(xa, xb)
        assert ea == eb
    # and the estimate is the offset from the first trial's clock
    for j in (1, 2):
        est = hidden[j][1]
        assert est.confident
        assert est.shift * 0.01 == pytest.approx(drawn[j] - drawn[0], abs=0.002)
    # where nothing varies there is no shift
    still = _flights(Scenario(**{**base.__dict__, "disturbance": _Late(offsets[:1] * 3)}), 3)
    assert all(e.shift == 0.0 for _, e in still[1:])


class _Kept:
    """A law that keeps the feedforward (a frozen learned one)."""

    name = "kept"

    def update(self, ff, record, step):
        from quadilc.learning.laws import LawUpdate

        return LawUpdate(ff.copy(), step.memory)


def test_a_learned_feedforward_flown_on_another_clock_does_better_aligned(tmp_path):
    import copy

    # learned on trials whose disturbance clock moves, then flown once more far from them
    offsets = (0.0, 0.03, -0.02, 0.01, 0.07)
    sc = Scenario(params=QuadrotorParams.paper(), reference=Circle(),
                  grid=TimeGrid(4.0, 0.01, 10), initial="trim", disturbance=_Late(offsets))
    ctl = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=4.0)
    ctl.clock = ClockSettings()
    for j in range(4):
        run_trial(sc, ctl, trial=j)
    path = ctl.save(tmp_path / "memory.npz")
    rmse = {}
    for how in ("online", "prior", "none"):
        flown = copy.deepcopy(ctl)
        flown.law = _Kept()
        if how == "prior":  # read at the mean of the offsets so far, never re-estimated
            flown.clock = ClockSettings(first=10.0, window=10.0)
        if how == "none":
            flown.clock, flown._offsets = None, []
        rmse[how] = run_trial(sc, flown, trial=4).rmse_3d()
    assert rmse["online"] < rmse["prior"] < rmse["none"], rmse
    # the common clock persists with the memory
    again = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=4.0)
    again.load(path)
    np.testing.assert_array_equal(again._profile, ctl._profile)
    assert again._offsets == ctl._offsets


def test_a_config_names_a_bad_clock_field():
    from quadilc.experiments.config import ConfigError, parse_config

    raw = {"reference": {"type": "circle"}, "clock": {"max_offset": -1.0}}
    with pytest.raises(ConfigError, match="clock.max_offset"):
        parse_config(raw)
