"""The safety monitor's verdicts alone, on synthetic trials: a learning controller whose law
keeps the feedforward it flew and which identifies nothing, flown through ``compute()`` on
measurements the test sets."""

import numpy as np

from quadilc.experiments.registry import make_controller
from quadilc.learning.controller import LearningController
from quadilc.learning.laws import LawUpdate
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle


class Kept:
    """A law that keeps the feedforward it flew."""

    name = "kept"

    def update(self, ff, record, step):
        return LawUpdate(ff.copy(), step.memory)


def monitored(duration: float = 0.5) -> LearningController:
    """``mpc-ilc`` on a circle for ``duration`` s (50 periods at 0.5 s), learning nothing."""
    ctl = make_controller("mpc-ilc", Circle(), QuadrotorParams.paper(), duration=duration)
    assert isinstance(ctl, LearningController)
    ctl.law, ctl.identification = Kept(), None
    return ctl


def fly_offset(ctl: LearningController, offset_m: float) -> bool:
    """One trial whose measured position is the reference's shifted by ``offset_m`` on x
    (a 3-D RMSE of ``offset_m``); True when the monitor rolled it back."""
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
