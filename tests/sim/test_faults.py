import numpy as np
import pytest

from quadilc.experiments.config import ConfigError, load_config, parse_config
from quadilc.experiments.registry import make_controller
from quadilc.plant.mixer import rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover
from quadilc.sim.faults import (
    ActuatorSaturation,
    GustBurst,
    MeasurementDropout,
    RotorLoss,
    make_fault,
)
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
HOVER = Hover(point=(0, 0, 1))


def _fly(faults, name="mpc", duration=4.0):
    sc = Scenario(params=P, reference=HOVER, grid=TimeGrid(duration, 0.01, 10), faults=faults)
    return run_trial(sc, make_controller(name, HOVER, P, duration=duration))


def test_a_weak_rotor_is_felt_and_flown_through():
    healthy = _fly(())
    weak = _fly((RotorLoss(rotor=0, start=1.0, efficiency=0.7),))
    assert weak.status.ok and weak.events == ("rotor 1 at 70% from 1.0 s",)
    assert weak.max_error() > 10 * healthy.max_error() + 1e-4
    assert np.abs(weak.position_error[-50:]).max() < 0.05  # and recovered


def test_nan_measurements_give_safe_commands_and_are_counted():
    res = _fly((MeasurementDropout(start=1.0, end=1.2, mode="nan"),))
    assert res.status.ok and np.all(np.isfinite(res.inputs))
    assert res.diagnostics.nonfinite_measurements == 20


def test_a_frozen_sensor_is_flown_through():
    res = _fly((MeasurementDropout(start=1.0, end=1.3, mode="hold"),))
    assert res.status.ok and res.max_error() < 0.5


def test_a_gust_beyond_the_envelope_ends_the_trial_with_a_reason():
    res = _fly((GustBurst(start=1.0, end=3.0, force=(60.0, 0.0, 0.0)),))
    assert not res.status.ok and res.status.time > 1.0
    assert np.all(np.isfinite(res.states))


def test_rotor_ceiling_is_enforced_during_saturation():
    res = _fly((ActuatorSaturation(start=1.0, end=2.0, max_rotor_thrust=2.2),))
    assert res.status.ok
    # the plant applied at most the lowered ceiling in that stretch
    stretch = rotor_forces(res.applied_inputs[100:200], P)
    assert stretch.max() <= 2.2 + 1e-9 and rotor_forces(res.applied_inputs[:100], P).max() > 0


def test_the_shipped_fault_scenario_is_flown_by_every_controller():
    cfg = load_config("configs/faults.toml")
    for name in cfg.controllers:
        ctl = make_controller(name, cfg.scenario.reference, cfg.model)
        res = run_trial(cfg.scenario, ctl)
        assert res.status.ok, (name, res.status)
        assert len(res.events) == 5


@pytest.mark.parametrize("spec,key", [({"type": "rotor_loss", "rotor": 7, "start": 1.0}, "rotor"),
                                      ({"type": "gust_burst", "start": 2.0, "end": 1.0}, "end"),
                                      ({"type": "rotor_loss", "rotor": 1, "start": 1.0,
                                        "efficiency": 2.0}, "efficiency"),
                                      ({"type": "meteor"}, "type"),
                                      ({"type": "gust_burst", "start": 0, "end": 1,
                                        "forse": [1, 0, 0]}, "forse"),
                                      ({"type": "gust_burst", "end": 1.0,
                                        "force": [1, 0, 0]}, r"start: missing")])
def test_bad_faults_name_the_key(spec, key):
    with pytest.raises(ValueError, match=key):
        make_fault(spec)
    raw = {"faults": [spec]}
    with pytest.raises(ConfigError, match=key):
        parse_config(raw)


def test_faults_window_is_half_open():
    from quadilc.sim.faults import MEAS_NAN, schedule

    sched = schedule((MeasurementDropout(start=0.5, end=0.7, mode="nan"),),
                     TimeGrid(1.0, 0.1, 1), P.max_rotor_thrust)
    assert [int(m == MEAS_NAN) for m in sched.measurement] == [0] * 5 + [1] * 2 + [0] * 3


def test_a_fault_that_would_start_after_the_trial_is_refused():
    raw = {"grid": {"duration": 2.0},
           "faults": [{"type": "gust_burst", "start": 3.0, "end": 4.0, "force": [1, 0, 0]}]}
    with pytest.raises(ConfigError, match=r"^faults\[0\]\.start: 3.0 s is not inside the trial"):
        parse_config(raw)
