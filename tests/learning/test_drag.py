"""Learning under unmodelled rotor drag: mass and drag identified together (learning/drag.py)."""

import numpy as np
import pytest

from quadilc.control.controllers import drag_from_vehicle
from quadilc.experiments.config import parse_config, read_toml
from quadilc.learning.drag import DragModelPlant, identify_with_drag
from quadilc.learning.identification import identify
from quadilc.plant.dynamics import paper_plant
from quadilc.plant.integrators import advance
from quadilc.sim.runner import run_trial


def _rigid_body(seconds=6.0, mass=0.8, drag_scale=1.0):
    """The rigid-body plant (paper vehicle, rotor drag, no motor lag) with the paper
    disturbance; the controllers' model keeps 0.8 kg and no drag."""
    raw = read_toml("configs/rigid-body.toml")
    raw["vehicle"] = {**raw["vehicle"], "motor_time_constant": 0.0, "mass": mass,
                      "thrust_to_weight": 2.5 * 0.8 / mass, "drag_scale": drag_scale}
    raw["model"] = {"mass_scale": 0.8 / mass}
    raw["grid"] = {"duration": seconds}
    raw["experiment"] = {**raw["experiment"], "controllers": ["mpc-ilc"]}
    return parse_config(raw, "drag")


def _fits_after_one_trial(cfg):
    """``mpc-ilc`` flies one trial of ``cfg``: the learner, the joint mass-and-drag fit of
    its record and the mass fitted alone."""
    learner = cfg.controller("mpc-ilc")
    run_trial(cfg.scenario, learner, trial=0)
    rec, model = learner.last_record, learner.nominal_model
    return (learner, identify_with_drag(rec.states, rec.commands, model, rec.control_period),
            identify(rec.states, rec.commands, model, rec.control_period))


@pytest.mark.parametrize("mass", [0.8, 0.64])
def test_mass_and_drag_are_identified_together(mass):
    cfg = _rigid_body(mass=mass)
    learner, found, alone = _fits_after_one_trial(cfg)
    assert found is not None
    # within the identification's deadband (what the learner takes as no mismatch); the
    # plant's translational lift, unmodelled here, makes a vehicle look lighter
    assert found.vehicle.mass == pytest.approx(mass, rel=0.03)
    # the mass fitted alone takes the drag for mass: off by more than its 3 % deadband
    assert abs(alone.mass / mass - 1.0) > 0.03
    # the vehicle description's linear rotor drag (the plant adds frame drag, inflow)
    ref = np.array(drag_from_vehicle(cfg.scenario.params))
    assert found.drag[:2] == pytest.approx(ref[:2], rel=0.15)
    assert found.drag[2] == pytest.approx(ref[2], rel=0.25)
    # and the learner linearized about that vehicle
    assert learner.identified.mass == found.vehicle.mass
    assert np.allclose(learner.identified_drag, found.drag)


def test_no_drag_is_identified_where_there_is_none():
    cfg = parse_config({**read_toml("configs/paper.toml"), "grid": {"duration": 6.0}}, "paper")
    learner = cfg.controller("mpc-ilc")
    run_trial(cfg.scenario, learner, trial=0)
    rec = learner.last_record
    found = identify_with_drag(rec.states, rec.commands, learner.nominal_model,
                               rec.control_period)
    assert found is not None and not np.any(found.drag)
    assert found.vehicle.mass == learner.nominal_model.mass


def test_the_drag_model_plant_decelerates_as_its_drag_says():
    model = parse_config(read_toml("configs/paper.toml"), "paper").model
    paper = paper_plant(model)
    drag = np.array([0.5, 0.5, 1.0])
    x = np.zeros(12)
    x[6:9] = [2.0, -1.0, 0.5]
    hover = np.array([model.mass * model.gravity, 0.0, 0.0, 0.0])
    out = []
    for bundle in (paper, DragModelPlant(paper, drag)):
        xs = x.copy()
        advance(bundle, xs, np.zeros(4), hover, np.zeros((21, 6)), 0.001, 10,
                model.max_rotor_thrust, np.ones(4))
        out.append(xs)
    dv = (out[1][6:9] - out[0][6:9]) / 0.01
    assert dv == pytest.approx(-drag * x[6:9], rel=0.02)
    assert np.array_equal(out[1][:6] - out[0][:6] != 0, [True] * 3 + [False] * 3)


def _ten_trials(cfg):
    """``mpc-ilc`` flies ten trials of ``cfg``: 3-D RMSE per trial (10,), m, and whether the
    safety monitor rolled any back."""
    ctl = cfg.controller("mpc-ilc")
    r3 = np.array([run_trial(cfg.scenario, ctl, trial=j).rmse_3d() for j in range(10)])
    return r3, any(e.rolled_back for e in ctl.events)


def test_mpc_ilc_under_unmodelled_drag_meets_the_mismatch_targets():
    # the vehicle starts in the trim of its drag (plant/trim.py); started drag-free it
    # decelerated by 1.9 m/s² with its pitch authority saturated, a start transient that
    # repeated every trial and held the learning at 9.5 mm
    r3, rolled_back = _ten_trials(_rigid_body(seconds=20.0))
    # issue 13, item 4: never worse than the trial before (2 %, no rollback), <= 10 mm 3-D
    # at trial 5, <= 5 mm at trial 10
    assert not rolled_back
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert r3[4] <= 0.010 and r3[9] <= 0.005, r3


@pytest.mark.slow
def test_mpc_ilc_on_rotorpy_meets_the_mismatch_targets():
    """configs/rotorpy.toml as shipped: RotorPy 3.0.0's plant through cmd_ctbm, rotor drag,
    30 ms rotor lag; about a minute of wall time."""
    pytest.importorskip("rotorpy.vehicles.multirotor")
    r3, rolled_back = _ten_trials(parse_config(read_toml("configs/rotorpy.toml"), "rotorpy"))
    # issue 13, item 4, as above
    assert not rolled_back
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert r3[4] <= 0.010 and r3[9] <= 0.005, r3


def test_mass_and_drag_identified_on_rotorpy():
    """RotorPy's plant (rotor drag, induced inflow, 30 ms rotor lag): the mass fit alone
    read the drag as mass; fitted together the mass is the vehicle's."""
    pytest.importorskip("rotorpy.vehicles.multirotor")
    raw = read_toml("configs/rotorpy.toml")
    raw["grid"] = {"duration": 10.0}
    raw["experiment"] = {**raw["experiment"], "controllers": ["mpc-ilc"], "trials": 1}
    _, found, alone = _fits_after_one_trial(parse_config(raw, "rotorpy"))
    assert found is not None
    assert found.vehicle.mass == pytest.approx(0.8, rel=0.03)
    assert abs(alone.mass / 0.8 - 1.0) > 0.03
    assert found.drag[0] > 0.0 and found.drag[2] > 0.0


def test_mass_and_drag_are_fitted_together_on_a_synthetic_flight():
    """A synthetic vehicle with body-frame linear drag (exact, no controller): the joint fit
    finds its mass and drag; the mass fitted alone reads the drag as mass."""
    from quadilc.experiments.config import load_config
    from quadilc.plant.rotations import rotations_zyx

    model = load_config("configs/paper.toml").model
    mass, drag, dt, n = 0.7, np.array([0.4, 0.4, 0.2]), 0.01, 3000
    t = np.arange(n) * dt
    ang = np.stack([0.2 * np.sin(0.5 * t), 0.2 * np.sin(0.3 * t + 1.0),
                    0.3 * np.sin(0.2 * t)], axis=1)
    u1 = mass * 9.81 * (1.0 + 0.2 * np.sin(0.4 * t))
    rot = rotations_zyx(ang)
    states = np.zeros((n, 12))
    states[:, 3:6] = ang
    for k in range(n - 1):  # the velocity's mid-period derivative, as the fit reads it
        rm = 0.5 * (rot[k] + rot[k + 1])
        r3, um = rm[:, 2], 0.5 * (u1[k] + u1[k + 1])
        a = np.diag(drag)
        m_drag = rm @ a @ rm.T
        rhs = states[k, 6:9] + dt * (um * r3 / mass - np.array([0, 0, 9.81])
                                     - 0.5 * m_drag @ states[k, 6:9])
        states[k + 1, 6:9] = np.linalg.solve(np.eye(3) + 0.5 * dt * m_drag, rhs)
    commands = np.zeros((n, 4))
    commands[:-1, 0] = 0.5 * (u1[:-1] + u1[1:])
    commands[-1, 0] = u1[-1]
    found = identify_with_drag(states, commands, model, dt)
    assert found is not None and found.vehicle.mass == pytest.approx(mass, rel=0.01)
    assert found.drag == pytest.approx(drag, rel=0.05)
    blind = identify(states, commands, model, dt)
    assert blind is not None and abs(blind.fitted_mass / mass - 1.0) > 0.03
