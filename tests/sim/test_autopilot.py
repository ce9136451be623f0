import numpy as np
import pytest

from quadilc.control.cascade import OUTPUT_RATES
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.inner_loop import identify
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.autopilot import AutopilotSettings
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
D = PaperDisturbance(gains=(0.027,) * 3 + (0.0019, 0.0019, 0.00011))


def test_mpc_ilc_learns_around_a_rate_autopilot_it_does_not_know():
    sc = Scenario(P, Lemniscate(), D, TimeGrid(20.0, 0.01, 10),
                  autopilot=AutopilotSettings(mode="rates"))
    ctl = make_controller("mpc-ilc", sc.reference, P, output="rates")
    rmse = [run_trial(sc, ctl, j).rmse_3d() for j in range(5)]
    assert all(b <= a for a, b in zip(rmse, rmse[1:], strict=False)), rmse  # every trial
    assert rmse[4] <= 0.010, rmse  # issue target: <= 10 mm 3-D at trial 5


def test_setpoints_reach_the_plant_through_the_autopilot():
    sc = Scenario(P, Lemniscate(), grid=TimeGrid(2.0, 0.01, 10),
                  autopilot=AutopilotSettings(mode="attitude"))
    res = run_trial(sc, make_controller("mpc", sc.reference, P, duration=2.0,
                                        output="attitude"))
    assert res.status.ok
    # the commands are angles (rad) and the rotors produced something else: moments
    assert np.abs(res.inputs[:, 1:3]).max() <= 0.6 + 1e-12  # the cascade's tilt bound
    assert not np.allclose(res.applied_inputs[:, 1:], res.inputs[:, 1:])
    with pytest.raises(ValueError, match="^output"):
        make_controller("se3", sc.reference, P, output="rates")


def test_the_rate_loop_is_identified_from_a_known_response():
    # a synthetic first-order rate response per axis, c (sp − η̇), sampled like a flight
    # (the attitude loop's, in body axes: tests/learning/test_inner_loop.py)
    rng = np.random.default_rng(0)
    t, n = 0.01, 3000
    c_true = np.array([9.0, 10.0, 4.0])
    states, commands = np.zeros((n, 12)), np.zeros((n, 4))
    sp = np.cumsum(rng.normal(scale=0.05, size=(n, 3)), axis=0) * 0.1
    for k in range(n - 1):
        rate = states[k, 9:12]
        commands[k, 1:] = sp[k]
        states[k + 1, 9:12] = rate + t * c_true * (sp[k] - rate)  # level: body = Euler rates
    commands[-1, 1:] = sp[-1]
    a, c = identify(states, commands, OUTPUT_RATES, t)
    np.testing.assert_allclose(c, c_true, rtol=0.02)
    assert np.all(a == 0)


def test_mpc_ilc_learns_around_an_attitude_autopilot_every_trial():
    # issue 15 item 1: attitude setpoints through the simulated autopilot (attitude P 5 1/s
    # around the rate PID); the setpoints lead by the cascade's attitude_lead (0.15 s), which
    # took trial 1 from 289 to 91 mm and removed the worse second trial (331 mm)
    sc = Scenario(P, Lemniscate(), D, TimeGrid(20.0, 0.01, 10),
                  autopilot=AutopilotSettings(mode="attitude"))
    ctl = make_controller("mpc-ilc", sc.reference, P, output="attitude")
    rmse = [run_trial(sc, ctl, j).rmse_3d() for j in range(5)]
    assert all(b <= a for a, b in zip(rmse, rmse[1:], strict=False)), rmse  # every trial
    assert rmse[4] <= 0.010, rmse


@pytest.mark.parametrize("budget", [0.1, 0.05])
def test_rate_setpoints_stay_within_what_the_rotors_can_give(budget):
    # a proportional rate loop asks for k I (ω_sp − ω): the cascade keeps each roll/pitch
    # rate error within the attitude loop's angular-acceleration limit times the budget time
    # (and yaw within its own), whatever the attitude error asks for
    from dataclasses import replace

    from quadilc.control.controllers import CascadeSettings, FeedbackController, command_limits
    from quadilc.experiments.registry import feedback_settings
    from quadilc.plant.rotations import body_rates
    from quadilc.sim.runner import initial_state

    ref = Lemniscate()
    base = feedback_settings("mpc", "rates")
    assert isinstance(base, CascadeSettings)
    settings = replace(base, tilt_budget_time=budget)
    _, att = command_limits(P, settings)
    free = FeedbackController(ref, P, replace(settings, tilt_budget_time=0.0), 0.01, "mpc", 2.0)
    bounded = FeedbackController(ref, P, settings, 0.01, "mpc", 2.0)
    x = initial_state(P, ref, "reference")
    x[3] += 0.4  # a roll error the attitude gain turns into a large rate error
    x[4] -= 0.3
    meas = np.empty(3)
    body_rates(x[3], x[4], x[9:12], meas)
    free.begin_trial()
    bounded.begin_trial()
    u_free = free.compute(0.0, x.copy())
    u = bounded.compute(0.0, x.copy())
    limit = att[:2, 1] * budget
    assert np.all(np.abs(u_free[1:3] - meas[:2]) > limit)  # the case binds
    assert np.all(np.abs(u[1:3] - meas[:2]) <= limit * (1 + 1e-12)), (u, meas, limit)
    assert u[0] == u_free[0]  # thrust is not touched
