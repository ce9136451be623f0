"""The vehicle is identified from a trial once, however many parts of the learner read it
(the re-modelling, the rehearsal, the rollback's check, the drift follower)."""

import pytest

import quadilc.learning.controller as controller_module
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial


@pytest.mark.parametrize("name", ["mpc-ilc", "mpc-ilc-adaptive"])
def test_each_trial_is_identified_once(monkeypatch, name):
    calls = []
    real = controller_module.identify_with_drag

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(controller_module, "identify_with_drag", counted)
    vehicle = QuadrotorParams.paper()
    scenario = Scenario(vehicle.scaled(mass=1.1), Lemniscate(),
                        PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 3),
                        TimeGrid(2.0, 0.01, 10))
    ctl = make_controller(name, scenario.reference, vehicle, duration=2.0)
    for j in range(3):
        run_trial(scenario, ctl, j)
    assert len(calls) == 3
