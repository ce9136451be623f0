"""RotorPy 3.0.0 as a plant behind the paper's input contract, and its SE3Control peer."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rotorpy.vehicles.multirotor")

from quadilc.plant.flatness import thrust_and_attitude  # noqa: E402
from quadilc.plant.params import QuadrotorParams  # noqa: E402
from quadilc.plant.rigid_body import (  # noqa: E402
    ROTORPY_GRAVITY,
    RigidBodyParams,
    RigidBodyQuadrotor,
    paper_state_to_rigid,
)
from quadilc.plant.rotorpy_backend import (  # noqa: E402
    PAPER_KD_ATT,
    PAPER_KP_ATT,
    RotorPyPlant,
    SE3Gains,
    fly_se3control,
    rotorpy_available,
)
from quadilc.references.trajectories import Hover, Lemniscate  # noqa: E402

TIGHT = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-10}
PAPER = QuadrotorParams.paper()


@pytest.fixture(scope="module")
def plant() -> RotorPyPlant:
    return RotorPyPlant.paper()


def weight(p: RotorPyPlant) -> float:
    return p.params.mass * p.params.gravity


def test_paper_vehicle_parameters(plant):
    assert rotorpy_available()
    expected = RigidBodyParams.from_quadrotor(PAPER, motor_time_constant=0.03)
    assert plant.params == expected
    assert plant.vehicle.g == PAPER.gravity  # RotorPy's 9.81 replaced by the paper's 9.8
    assert np.allclose(plant.quad_params["kp_att"], PAPER_KP_ATT)
    assert np.allclose(plant.quad_params["kd_att"], PAPER_KD_ATT)


def test_a_rotorpy_vehicle_file():
    from rotorpy.vehicles.hummingbird_params import quad_params

    p = RotorPyPlant(quad_params)
    assert p.params.gravity == ROTORPY_GRAVITY
    assert p.params.input_arm_length == pytest.approx(0.17)
    p.reset(np.zeros(12))
    p.advance(np.array([weight(p), 0, 0, 0]))
    assert np.allclose(p.state12(), 0.0, atol=1e-9)


def test_reset_and_read_back(plant):
    x12 = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3, 0.5, 0.6, -0.7, 0.2, -0.1, 0.4])
    plant.reset(x12, t=2.0, rotor_speeds=np.full(4, 700.0))
    assert plant.time == 2.0
    assert np.allclose(plant.state12(), x12, atol=1e-12)
    raw = plant.raw_state()
    assert set(raw) == {"x", "v", "q", "w", "wind", "rotor_speeds"}
    assert np.allclose(raw["rotor_speeds"], 700.0)
    rigid = paper_state_to_rigid(x12, np.full(4, 700.0))
    assert np.allclose(raw["q"], rigid[6:10]) and np.allclose(plant.body_rates(), rigid[10:13])
    raw["x"][0] = 99.0  # a copy: the plant is untouched
    assert plant.state12()[0] == pytest.approx(1.0)


def test_hover_holds_and_applied_input(plant):
    plant.reset(np.zeros(12))
    u = np.array([weight(plant), 0.0, 0.0, 0.0])
    for _ in range(50):
        applied = plant.advance(u, None, 0.001, 10)
    assert np.allclose(applied, u, atol=1e-12)
    assert np.max(np.abs(plant.state12())) < 1e-9
    assert plant.time == pytest.approx(0.5)


def test_agrees_with_the_rigid_body_plant_under_disturbance():
    """Same vehicle, inputs and half-step disturbance: RotorPy (tight tolerance) and the
    compiled plant fly the same states."""
    rp = RotorPyPlant.paper(integrator_kwargs=TIGHT)
    mine = RigidBodyQuadrotor(rp.params)
    rng = np.random.default_rng(0)
    x12 = np.array([0, 0, 0, 0.05, -0.1, 0.3, 1.0, 0.5, 0, 0.1, -0.2, 0.3])
    rp.reset(x12)
    x = mine.from_paper_state(x12)
    for _ in range(8):
        u = np.array([8.0, 0.1, -0.1, 0.01]) + rng.normal(size=4) * 0.05
        d = rng.normal(size=(21, 6)) * np.array([0.5, 0.5, 0.5, 0.01, 0.01, 0.01])
        applied_rp = rp.advance(u, d, 0.001, 10)
        x, applied = mine.advance(x, u, 0.001, 10, d)
        assert np.allclose(applied_rp, applied, atol=1e-12)
        assert np.max(np.abs(rp.rigid_state() - x)) < 1e-6


def test_disturbance_pushes_the_vehicle():
    plant = RotorPyPlant.paper(aero=False)  # no drag to slow it
    plant.reset(np.zeros(12))
    d = np.zeros((21, 6))
    d[:, 0] = plant.params.mass * 1.0  # world force -d: -1 m/s² along x
    for _ in range(10):
        plant.advance(np.array([weight(plant), 0, 0, 0]), d, 0.001, 10)
    x12 = plant.state12()
    assert x12[6] == pytest.approx(-0.1, rel=1e-6)
    assert x12[0] == pytest.approx(-0.5 * 0.1**2, rel=1e-6)


def test_yaw_stays_continuous_across_pi():
    plant = RotorPyPlant.paper(aero=False)
    x12 = np.zeros(12)
    x12[5] = math.pi - 0.05
    x12[11] = 10.0  # yaw rate, no yaw torque commanded: it coasts through several turns
    plant.reset(x12)
    for _ in range(50):
        plant.advance(np.array([weight(plant), 0, 0, 0]), None, 0.001, 10)
        psi = plant.state12()[5]
    assert psi == pytest.approx(math.pi - 0.05 + 5.0, abs=1e-6)


def test_body_rate_command(plant):
    plant.reset(np.zeros(12))
    for _ in range(100):
        plant.advance_ctbr(weight(plant), np.array([0.0, 0.0, 0.5]), None, 0.001, 10)
    # RotorPy's rate loop: first order at k_w = 1/s, plus the 30 ms motor lag
    assert plant.body_rates()[2] == pytest.approx(0.5 * (1 - math.exp(-1.0)), rel=0.1)


def test_attitude_command(plant):
    plant.reset(np.zeros(12))
    q = np.array([math.sin(0.01), 0.0, 0.0, math.cos(0.01)])  # roll 0.02 rad
    for _ in range(100):
        plant.advance_ctatt(weight(plant), q, None, 0.001, 10)
    assert plant.state12()[3] == pytest.approx(0.02, rel=0.05)


def test_input_errors(plant):
    fresh = RotorPyPlant.paper()
    with pytest.raises(RuntimeError, match="reset"):
        fresh.advance(np.zeros(4))
    plant.reset(np.zeros(12))
    with pytest.raises(ValueError, match="d_half"):
        plant.advance(np.zeros(4), np.zeros((5, 6)), 0.001, 10)
    with pytest.raises(ValueError, match="u"):
        plant.advance(np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="quaternion"):
        plant.advance_ctatt(8.0, np.zeros(4))
    with pytest.raises(ValueError, match="n_sub"):
        plant.advance(np.zeros(4), None, 0.001, 0)


def test_se3control_peer_tracks_and_checks_its_run():
    ref = Lemniscate()
    start = np.zeros(12)
    start[:3] = ref.evaluate(0.0).position[0]
    flight = fly_se3control(RotorPyPlant.paper(), Hover(point=(0.0, 4.0, 0.0)), start,
                            duration=1.0)
    assert flight.states.shape == (101, 12) and flight.rmse_3d < 1e-6  # holds its hover
    with pytest.raises(ValueError, match="duration"):
        fly_se3control(RotorPyPlant.paper(), ref, start, duration=1.005)
    with pytest.raises(ValueError, match="disturbance"):
        fly_se3control(RotorPyPlant.paper(), ref, start, duration=1.0,
                       disturbance=np.zeros((10, 6)))
    with pytest.raises(ValueError, match="kp_att"):
        SE3Gains(kp_att=(1.0, 2.0))  # type: ignore[arg-type]


def test_se3control_on_the_lemniscate():
    """A short peer flight on the paper's lemniscate from the reference's own start."""
    ref = Lemniscate()
    # the start on the reference (flat inversion), as the closed loop starts
    h = 1e-5
    s = ref.evaluate(np.array([-h, 0.0, h]))
    thrust, phi, theta = thrust_and_attitude(s.acceleration, s.yaw, PAPER.mass, PAPER.gravity)
    start = np.concatenate([s.position[1], [phi[1], theta[1], s.yaw[1]], s.velocity[1],
                            [(phi[2] - phi[0]) / (2 * h), (theta[2] - theta[0]) / (2 * h),
                             s.yaw_rate[1]]])
    plant = RotorPyPlant.paper()
    speeds = np.full(4, math.sqrt(thrust[1] / 4 / plant.params.thrust_coefficient))
    flight = fly_se3control(plant, ref, start, duration=2.0, start_rotor_speeds=speeds)
    # SE3Control tracks this vehicle to about 0.1 m (0.13 m over the full 20 s)
    assert flight.rmse_3d < 0.15
    # with RotorPy's scalar attitude gains the yaw loop saturates and the vehicle departs
    bad = fly_se3control(plant, ref, start, duration=2.0, start_rotor_speeds=speeds,
                         gains=SE3Gains(kp_att=(310.0, 310.0, 310.0),
                                        kd_att=(57.0, 57.0, 57.0)))
    assert bad.rmse_3d > 2 * flight.rmse_3d


def test_rigid_params_drive_the_backend_too():
    rb = RigidBodyParams.from_quadrotor(PAPER, layout="x", motor_time_constant=0.02)
    p = RotorPyPlant(rb, aero=False)
    assert p.params == rb
    p.reset(np.zeros(12))
    p.advance(np.array([weight(p), 0.01, 0.0, 0.0]), None, 0.001, 10)
    assert p.body_rates()[0] > 0.0  # positive u2 rolls positive on the X layout too


def test_an_external_plant_starts_with_the_rotor_forces_the_compiled_plants_start_with():
    # the runner gives every plant the start's rotor forces (the tilted start's thrust);
    # RotorPy would otherwise start at the level-hover speed, short of that thrust
    from quadilc.sim.external import ExternalPlant
    from quadilc.sim.runner import initial_rotor_forces, initial_state

    rp = RotorPyPlant.paper()
    ref = Lemniscate()
    x12 = initial_state(PAPER, ref, "reference")
    forces = initial_rotor_forces(PAPER, ref, x12, "reference")
    assert forces.sum() > weight(rp) * 1.05  # the lemniscate starts tilted
    ExternalPlant(rp, "rates", PAPER.mass, PAPER.gravity).reset(x12, forces)
    np.testing.assert_allclose(rp.applied_input()[0], forces.sum(), rtol=1e-12)
    np.testing.assert_allclose(rp.state12(), x12, atol=1e-12)
    with pytest.raises(ValueError, match="^rotor_forces"):
        rp.reset(x12, rotor_forces=np.array([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="^rotor_forces"):
        rp.reset(x12, rotor_speeds=np.full(4, 400.0), rotor_forces=forces)
