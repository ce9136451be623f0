"""The start on the reference in the trim of the plant's own aerodynamics (plant/trim.py)."""

import numpy as np
import pytest

from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rigid_body import (
    VELOCITY,
    RigidBodyParams,
    RigidBodyQuadrotor,
    paper_state_to_rigid,
)
from quadilc.plant.trim import aerodynamic_description, start_force
from quadilc.references.trajectories import Circle, FigureEight, Lemniscate
from quadilc.sim.runner import initial_rotor_forces, initial_state

P = QuadrotorParams.paper()
VEHICLE = RigidBodyParams.from_quadrotor(P, motor_time_constant=0.03)


def _start_acceleration(params, ref):
    """The rigid body's acceleration (3,) m/s² at the start the runner gives ``params``."""
    x = initial_state(params, ref, "reference")
    speeds = np.sqrt(initial_rotor_forces(params, ref, x, "reference")
                     / VEHICLE.thrust_coefficient)
    return RigidBodyQuadrotor(VEHICLE).derivatives(paper_state_to_rigid(x, speeds),
                                                   speeds)[VELOCITY]


@pytest.mark.parametrize("ref", [Lemniscate(), Circle(), FigureEight()],
                         ids=["lemniscate", "circle", "figure8"])
def test_a_vehicle_with_drag_starts_with_the_reference_acceleration(ref):
    want = ref.evaluate(0.0).acceleration[0]
    # the start is a vehicle already flying the reference: the plant's own derivative gives
    # the reference's acceleration (what is left: the body rates' share of the airspeed)
    assert np.abs(_start_acceleration(VEHICLE, ref) - want).max() < 1e-3
    # the drag-free inversion's start: the drag decelerates it (1.9 m/s² on the lemniscate)
    if not isinstance(ref, Circle):
        assert np.abs(_start_acceleration(P, ref) - want).max() > 0.1


def test_plants_without_aerodynamics_keep_the_drag_free_start():
    ref = Lemniscate()
    assert aerodynamic_description(P) is None
    assert aerodynamic_description(VEHICLE.without_aerodynamics()) is None
    assert start_force(VEHICLE.without_aerodynamics(), ref, np.zeros(1)) is None
    np.testing.assert_array_equal(initial_state(VEHICLE.without_aerodynamics(), ref,
                                                "reference"),
                                  initial_state(P, ref, "reference"))


def test_the_start_force_opposes_the_motion():
    ref = Lemniscate()
    d = start_force(VEHICLE, ref, np.zeros(1))[0]
    v = ref.evaluate(0.0).velocity[0]
    # the plant feels −d: a drag against the velocity, of about m · 0.48 1/s · 3.8 m/s
    assert np.linalg.norm(d) > 1.0
    assert d @ v > 0.9 * np.linalg.norm(d) * np.linalg.norm(v)


def test_the_trim_start_adds_the_drag_to_the_disturbance_force():
    ref = Lemniscate()
    force = np.tile([0.5, -0.2, 0.3], (3, 1))
    x = initial_state(VEHICLE, ref, "trim", force=force)
    speeds = np.sqrt(initial_rotor_forces(VEHICLE, ref, x, "trim", force[0])
                     / VEHICLE.thrust_coefficient)
    acc = RigidBodyQuadrotor(VEHICLE).derivatives(paper_state_to_rigid(x, speeds), speeds,
                                                  np.r_[force[0], np.zeros(3)])[VELOCITY]
    assert np.abs(acc - ref.evaluate(0.0).acceleration[0]).max() < 1e-3


def test_rotorpys_plant_starts_in_the_trim_of_its_own_description():
    pytest.importorskip("rotorpy.vehicles.multirotor")
    from quadilc.plant.rotorpy_backend import RotorPyPlant
    from quadilc.sim.external import ExternalPlant

    ref = Lemniscate()
    flown = ExternalPlant(RotorPyPlant.paper(), "moments", P.mass, P.gravity)
    np.testing.assert_allclose(initial_state(flown, ref, "reference"),
                               initial_state(VEHICLE, ref, "reference"), atol=1e-12)
    off = ExternalPlant(RotorPyPlant.paper(aero=False), "moments", P.mass, P.gravity)
    assert aerodynamic_description(off) is None
