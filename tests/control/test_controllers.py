import numpy as np
import pytest

from quadilc.control.base import Controller
from quadilc.control.controllers import CascadeSettings, FeedbackController
from quadilc.control.loop_laws import PIDGains
from quadilc.control.mpc import MPCSettings, build_axis_mpc, solve_axis_mpc
from quadilc.control.qp import QP_SOLVED
from quadilc.disturbances import Constant
from quadilc.experiments.registry import CONTROLLERS, FEEDBACK, make_controller
from quadilc.plant.mixer import rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle, Hover, Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_registered_controller_follows_the_contract(name):
    ref = Circle()
    ctl = make_controller(name, ref, P, duration=4.0)
    assert isinstance(ctl, Controller)
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(4.0, 0.01, 10))
    for trial in range(2):
        res = run_trial(sc, ctl, trial=trial)
        assert res.status.ok, (name, res.status)
        assert np.all(np.isfinite(res.inputs))
        assert res.diagnostics.steps == 400
        assert res.rmse_3d() < 0.3
        forces = rotor_forces(res.applied_inputs, P)
        assert forces.min() >= -1e-9 and forces.max() <= P.max_rotor_thrust + 1e-9


@pytest.mark.parametrize("name,bound", [("mpc", 0.01), ("pid", 0.01), ("smc", 0.05)])
def test_feedback_tracks_the_lemniscate_without_disturbance(name, bound):
    ref = Lemniscate()
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(20.0, 0.01, 10))
    res = run_trial(sc, make_controller(name, ref, P))
    assert res.status.ok
    assert np.all(res.rmse() < bound), res.rmse()


def test_mpc_is_offset_free_under_a_constant_disturbance():
    ref = Hover(point=(0, 0, 1))
    dist = Constant(value=(0.5, -0.4, 1.0, 0, 0, 0))
    sc = Scenario(params=P, reference=ref, disturbance=dist, grid=TimeGrid(20.0, 0.01, 10))
    res = run_trial(sc, make_controller("mpc", ref, P))
    assert res.status.ok
    final_error = np.abs(res.position_error[-100:]).max()
    assert final_error < 1e-4
    # the disturbance is real: without the correction it leaves an offset
    no_corr = CascadeSettings(position=MPCSettings(period=0.1, correction_gain=0.0),
                              attitude=FEEDBACK["mpc"].attitude)
    res0 = run_trial(sc, FeedbackController(ref, P, no_corr))
    assert np.abs(res0.position_error[-100:]).max() > 0.05


def test_axis_mpc_respects_active_bounds_exactly():
    data = build_axis_mpc(MPCSettings(period=0.1), 0.01)
    ff = np.zeros(10)
    move, status = solve_axis_mpc(data, 2.0, 0.0, ff, 0.0, -0.5, 0.5)
    assert status == QP_SOLVED
    assert move == pytest.approx(-0.5, abs=1e-12)  # far off: the lower bound is active
    free, _ = solve_axis_mpc(data, 2.0, 0.0, ff, 0.0, -100.0, 100.0)
    assert free < -0.5  # and the unconstrained move would have exceeded it


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="control_horizon"):
        MPCSettings(period=0.1, horizon=3, control_horizon=5)
    with pytest.raises(ValueError, match="horizon"):
        MPCSettings(period=0.1, horizon=0)
    with pytest.raises(ValueError, match="r"):
        MPCSettings(period=0.1, r=0.0)
    with pytest.raises(ValueError, match="position.period"):
        FeedbackController(Hover(), P, CascadeSettings(position=MPCSettings(period=0.015),
                                                       attitude=PIDGains(kp=1, kd=1)))


def test_nonfinite_measurement_gives_a_safe_command_and_is_counted():
    ref = Hover(point=(0, 0, 1))
    ctl = make_controller("mpc", ref, P)
    ctl.begin_trial()
    x = np.zeros(12)
    x[2] = 1.0
    ctl.compute(0.0, x)
    bad = x.copy()
    bad[0] = np.nan
    u = ctl.compute(0.01, bad)
    assert np.all(np.isfinite(u))
    assert ctl.diagnostics.nonfinite_measurements == 1
