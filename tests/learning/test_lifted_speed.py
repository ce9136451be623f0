"""The linearization's speed-ups change nothing: threads give the serial Jacobians bit for bit."""

import numpy as np

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning import lifted
from quadilc.learning.controller import LearningController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


def _flown_record():
    ref = Circle()
    sc = Scenario(P, ref, PaperDisturbance(gains=(0.02,) * 3 + (0.0,) * 3), TimeGrid(3.0, 0.01, 10))
    ctl = make_controller("mpc-ilc", ref, P, duration=3.0)
    assert isinstance(ctl, LearningController)
    run_trial(sc, ctl)
    assert ctl.last_record is not None
    return ctl, ctl.last_record


def test_threaded_linearization_is_the_serial_one_bit_for_bit(monkeypatch):
    ctl, rec = _flown_record()
    n = rec.steps
    monkeypatch.setattr(lifted, "_threads", lambda: 3)  # three uneven shares
    threaded = ctl.linearize(rec)
    monkeypatch.setattr(lifted, "_threads", lambda: 1)
    serial = ctl.linearize(rec)
    assert threaded.a.shape == (n, serial.a.shape[1], serial.a.shape[1])
    assert np.abs(serial.a).max() > 0.0 and np.abs(serial.b).max() > 0.0
    np.testing.assert_array_equal(threaded.a, serial.a)
    np.testing.assert_array_equal(threaded.b, serial.b)
