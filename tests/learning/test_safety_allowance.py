"""The safety monitor allows for what does not repeat: a trial worse than the previous one by
no more than the non-repeating part the last split measured is not read as a bad step, a
trial worse beyond it still is, and without a measurement the monitor is as before."""

import numpy as np
import pytest

from quadilc.experiments.registry import make_controller
from quadilc.learning.repeatability import Repeatability
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle

DURATION = 0.5  # s: 50 periods, flown through compute() with synthetic measurements


class _Kept:
    name = "kept"

    def update(self, ff, record, step):
        from quadilc.learning.laws import LawUpdate

        return LawUpdate(ff.copy(), step.memory)


def _fly(ctl, offset_m):
    """One trial whose measured position is the reference's shifted by ``offset_m`` on x
    (a 3-D RMSE of ``offset_m``); the monitor's verdict."""
    ctl.begin_trial()
    tables = ctl.feedback.tables
    for k in range(ctl.steps):
        x = np.zeros(12)
        x[:3] = tables.position[k]
        x[0] += offset_m
        x[6:9] = tables.velocity[k]
        ctl.compute(k * ctl.control_period, x)
    ctl.end_trial()
    return ctl.events[-1].rolled_back


def _controller():
    ctl = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=DURATION)
    ctl.law, ctl.identification = _Kept(), None
    return ctl


@pytest.mark.parametrize("nonrepeating, worse, rolled", [
    (None, 1.3, True),     # no measurement: the growth limit alone (1.2) rejects 1.3 x
    (0.0, 1.3, True),      # an exact prediction: as before
    (0.6, 1.3, False),     # 1.3 < 1.2 x hypot(1, 0.6) = 1.40: what does not repeat
    (0.6, 1.5, True),      # beyond it: still a bad step
    (0.3, 1.3, True),      # 1.2 x hypot(1, 0.3) = 1.25 < 1.3
])
def test_a_trial_worse_by_what_does_not_repeat_is_not_rolled_back(nonrepeating, worse, rolled):
    ctl = _controller()
    base = 0.01
    assert not _fly(ctl, base)
    if nonrepeating is not None:
        n = ctl.steps + 1
        ctl.repeatability = Repeatability(n * base ** 2, n * (nonrepeating * base) ** 2, n)
    assert _fly(ctl, worse * base) is rolled
