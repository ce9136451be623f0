"""The safety monitor allows for what does not repeat: a trial worse than the previous one by
no more than the non-repeating part the last split measured is not read as a bad step, a
trial worse beyond it still is, and without a measurement the monitor is as before."""

import pytest
from _monitor import fly_offset, monitored

from quadilc.learning.repeatability import Repeatability


@pytest.mark.parametrize("nonrepeating, worse, rolled", [
    (None, 1.3, True),     # no measurement: the growth limit alone (1.2) rejects 1.3 x
    (0.0, 1.3, True),      # an exact prediction: as before
    (0.6, 1.3, False),     # 1.3 < 1.2 x hypot(1, 0.6) = 1.40: what does not repeat
    (0.6, 1.5, True),      # beyond it: still a bad step
    (0.3, 1.3, True),      # 1.2 x hypot(1, 0.3) = 1.25 < 1.3
])
def test_a_trial_worse_by_what_does_not_repeat_is_not_rolled_back(nonrepeating, worse, rolled):
    ctl = monitored()
    base = 0.01
    assert not fly_offset(ctl, base)
    if nonrepeating is not None:
        n = ctl.steps + 1
        ctl.repeatability = Repeatability(n * base ** 2, n * (nonrepeating * base) ** 2, n)
    assert fly_offset(ctl, worse * base) is rolled
