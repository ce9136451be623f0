"""What keeps ``trial-variation``'s learning from rising: the split memory is not read
beyond the offsets it learned from, a retry that is not clearly better gives the rollback's
gain back, and a trial made worse by what changed around the step (not by the step) is not
rolled back when the rehearsal says the restored memory would fly it no better, once."""

import numpy as np
import pytest
from _monitor import fly_offset, monitored

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.clock import ClockSettings
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


def test_the_split_memory_is_not_read_beyond_the_offsets_it_learned_from():
    """C is the slope of a line through the offsets learned from: inside their range the
    read-out is A + σ C, outside it is held at the nearest end (no extrapolation)."""
    ctl = monitored()
    ctl.clock = ClockSettings(memory="split")
    rng = np.random.default_rng(0)
    a = rng.normal(size=ctl.feedforward.shape)
    c = rng.normal(size=ctl.feedforward.shape)
    ctl.feedforward, ctl.slope = a, c
    ctl._feedforward_bound = np.inf
    ctl._offsets = [0.0, -2.0]  # periods: σ = −0.2 at the far end (max_offset 0.1 s)
    np.testing.assert_allclose(ctl._read_at(-1.0), a - 0.1 * c)
    np.testing.assert_allclose(ctl._read_at(6.0), a)           # beyond 0: held at 0
    np.testing.assert_allclose(ctl._read_at(-5.0), a - 0.2 * c)  # beyond −2: held at −2


@pytest.mark.parametrize("retry, given_back", [
    (1.15, True),   # the rejected 1.3 is within 1.2 x 1.15: the retry is not clearly better
    (1.0, False),   # 1.3 > 1.2 x 1.0: the restored memory did better, the step was at fault
])
def test_a_retry_not_clearly_better_gives_the_rollbacks_gain_back(retry, given_back):
    ctl = monitored()
    base = 0.01
    assert not fly_offset(ctl, base)
    assert fly_offset(ctl, 1.3 * base)  # rolled back, the gain halved
    assert ctl.events[-1].gain_scale == 0.5
    assert not fly_offset(ctl, retry * base)  # the retry is learned from, never rolled back
    assert ctl.events[-1].gain_scale == (1.0 if given_back else 0.5)


def _scenario(gain):
    return Scenario(params=P, reference=Circle(), grid=TimeGrid(3.0, 0.01, 3),
                    disturbance=PaperDisturbance(gains=(gain,) * 3 + (0.0,) * 3))


def test_a_trial_worse_by_its_conditions_is_kept_once_a_bad_step_is_rolled_back():
    """After one trial the memory cancels the disturbance it showed. A trial whose
    disturbance is three times as large is worse than the monitor's bound with the step
    that helps it: the rehearsal on the trial (its identified vehicle, the disturbance it
    showed) predicts the restored memory flies it worse still, so it is kept. A second
    trial in a row over the bound is rolled back whatever the rehearsal says (where its
    model is wrong, the step it excused is caught there). A bad step (a bias added to the
    memory) on the trial's own conditions is rolled back."""
    ctl = make_controller("mpc-ilc", Circle(), P, duration=3.0)
    first = run_trial(_scenario(0.02), ctl, trial=0).rmse_3d()
    worse = run_trial(_scenario(0.06), ctl, trial=1)
    assert worse.rmse_3d() > ctl.safety.growth_limit * first
    assert not worse.diagnostics.rolled_back
    again = run_trial(_scenario(0.18), ctl, trial=2)
    assert again.diagnostics.rolled_back

    ctl = make_controller("mpc-ilc", Circle(), P, duration=3.0)
    run_trial(_scenario(0.02), ctl, trial=0)
    ctl.feedforward[:, 0] += 1.0  # m/s² on x: a step that hurts
    bad = run_trial(_scenario(0.02), ctl, trial=1)
    assert bad.diagnostics.rolled_back


def test_a_retry_on_another_loop_gives_the_gain_back():
    """The feedback re-modelled between the rejected trial and its retry (it followed a
    drift): the retry flew another loop, so even a much better retry does not convict the
    step."""
    from dataclasses import replace

    ctl = monitored()
    base = 0.01
    assert not fly_offset(ctl, base)
    assert fly_offset(ctl, 1.3 * base)
    ctl.set_feedback_model(replace(ctl.feedback.model, mass=1.02 * ctl.feedback.model.mass))
    assert not fly_offset(ctl, base)
    assert ctl.events[-1].gain_scale == 1.0
