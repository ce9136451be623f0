"""The linearization's speed-ups change nothing: threads give the serial Jacobians bit for bit."""

import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning import lifted
from quadilc.learning.controller import LearningController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


def _flown_record(name="mpc-ilc", drag=(0.0, 0.0, 0.0)):
    ref = Circle()
    sc = Scenario(P, ref, PaperDisturbance(gains=(0.02,) * 3 + (0.0,) * 3), TimeGrid(3.0, 0.01, 10))
    ctl = make_controller(name, ref, P, duration=3.0, drag=drag)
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
    lifted.forget(ctl.feedback)  # else the kept threaded model is returned
    serial = ctl.linearize(rec)
    assert serial is not threaded
    assert threaded.a.shape == (n, serial.a.shape[1], serial.a.shape[1])
    assert np.abs(serial.a).max() > 0.0 and np.abs(serial.b).max() > 0.0
    np.testing.assert_array_equal(threaded.a, serial.a)
    np.testing.assert_array_equal(threaded.b, serial.b)


@pytest.mark.parametrize(("name", "drag"), [("mpc-ilc", (0.0, 0.0, 0.0)),
                                            ("mpc-ilc", (0.45, 0.45, 0.87)),
                                            ("mpc-ilc-moments", (0.0, 0.0, 0.0))])
def test_block_jacobians_are_the_whole_period_differenced(monkeypatch, name, drag):
    """The cascade differenced block by block and the paper plant's exact RK4 tangent give the
    Jacobians of finite differences of the whole controller step and plant period, with the
    cascade's options on (a drag model, the moments' feedforward and dynamic authority)."""
    from dataclasses import replace

    from quadilc.plant.dynamics import paper_plant

    ctl, rec = _flown_record(name, drag)
    blocks = ctl.linearize(rec)
    monkeypatch.setattr(lifted, "CARRIED_STATE", np.array([-1]))  # not the cascade's layout
    lifted.forget(ctl.feedback)  # with a drag model both are differenced whole: one layout
    whole_step = ctl.linearize(rec)
    assert whole_step is not blocks
    scale = np.abs(whole_step.a).max()
    np.testing.assert_allclose(blocks.a, whole_step.a, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(blocks.b, whole_step.b, rtol=0, atol=1e-5 * np.abs(blocks.b).max())
    fb = ctl.feedback
    plant = paper_plant(replace(fb.model, motor_time_constant=0.0))
    d_zero = np.zeros((21, 6))
    exact, differenced = np.empty((12, 16)), np.empty((12, 16))
    for k in (0, rec.steps // 2, rec.steps - 1):
        u = rec.commands[k]
        lifted._paper_jacobian(plant, rec.states[k], u, fb.model.max_rotor_thrust, 0.001, 10,
                               exact)
        lifted._plant_jacobian_fd(plant, rec.states[k], u, fb.model.max_rotor_thrust, 0.001, 10,
                                  d_zero, differenced)
        np.testing.assert_allclose(exact, differenced, rtol=0, atol=1e-6 * np.abs(exact).max())
