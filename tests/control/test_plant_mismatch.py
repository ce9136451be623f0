"""Feedback on plants it was not built on: mpc against RotorPy's SE3Control, same run.

Same vehicle (the paper's, + layout, thrust-to-weight 2.5, 30 ms rotor lag, aerodynamics
on), same start on the reference (in the trim of the vehicle's drag, rotors at its thrust:
what the runner gives every controller), same trajectory, 100 Hz, 1 ms plant steps, no wind. The
peer is RotorPy's own SE3Control, flown on the same plant in the same test (issue 13 item 3):
``mpc`` with the drag model of the vehicle description must be no worse.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("rotorpy.controllers.quadrotor_control")

from quadilc.control.controllers import (  # noqa: E402
    CascadeSettings,
    FeedbackController,
    drag_from_vehicle,
)
from quadilc.experiments.registry import FEEDBACK  # noqa: E402
from quadilc.learning.inner_loop import identify_drag  # noqa: E402
from quadilc.plant.params import QuadrotorParams  # noqa: E402
from quadilc.plant.rigid_body import RigidBodyParams  # noqa: E402
from quadilc.plant.rotorpy_backend import (  # noqa: E402
    CompiledPeerPlant,
    RotorPyPlant,
    fly_se3control,
)
from quadilc.references import Reference  # noqa: E402
from quadilc.references.trajectories import Circle, FigureEight, Lemniscate  # noqa: E402
from quadilc.sim.external import ExternalPlant  # noqa: E402
from quadilc.sim.grid import TimeGrid  # noqa: E402
from quadilc.sim.runner import (  # noqa: E402
    Scenario,
    initial_rotor_forces,
    initial_state,
    run_trial,
)

P = QuadrotorParams.paper()
VEHICLE = RigidBodyParams.from_quadrotor(P, motor_time_constant=0.03)


def mpc(drag: bool) -> CascadeSettings:
    base = FEEDBACK["mpc"]
    assert isinstance(base, CascadeSettings)
    return replace(base, drag=drag_from_vehicle(VEHICLE)) if drag else base


def fly_mpc(plant: object, ref: Reference, duration: float, drag: bool = True):
    sc = Scenario(params=plant, reference=ref, grid=TimeGrid(duration=duration))
    return run_trial(sc, FeedbackController(ref, P, mpc(drag), 0.01, "mpc", duration))


def peer_start(flown: object, ref: Reference) -> dict[str, np.ndarray]:
    """The start the runner gives ``mpc`` on ``flown``, for SE3Control: the 12-state and
    the rotor speeds."""
    start = initial_state(flown, ref, "reference")
    forces = initial_rotor_forces(flown, ref, start, "reference")
    return {"start": start,
            "start_rotor_speeds": np.sqrt(forces / VEHICLE.thrust_coefficient)}


def test_drag_from_a_vehicle_description():
    d = drag_from_vehicle(VEHICLE)
    w = VEHICLE.hover_rotor_speed
    assert d == pytest.approx((4 * w * VEHICLE.rotor_drag_coefficient / 0.8,) * 2
                              + (4 * w * VEHICLE.induced_inflow_coefficient / 0.8,))
    assert drag_from_vehicle(P) == (0.0, 0.0, 0.0)  # the paper model has no drag
    with pytest.raises(ValueError, match="^drag"):
        replace(mpc(False), drag=(-1.0, 0.0, 0.0))


@pytest.mark.parametrize("ref", [Lemniscate(), Circle(), FigureEight()],
                         ids=["lemniscate", "circle", "figure8"])
def test_mpc_no_worse_than_se3control_on_the_rigid_body(ref):
    peer = fly_se3control(CompiledPeerPlant(VEHICLE), ref, duration=20.0,
                          **peer_start(VEHICLE, ref)).rmse_3d
    res = fly_mpc(VEHICLE, ref, 20.0)
    assert res.status.ok
    assert res.rmse_3d() <= peer, (res.rmse_3d(), peer)
    # the drag model is what does it: without it mpc is behind on the lemniscate
    if isinstance(ref, Lemniscate):
        assert fly_mpc(VEHICLE, ref, 20.0, drag=False).rmse_3d() > peer


def test_mpc_no_worse_than_se3control_on_rotorpy():
    # 10 s of the lemniscate (a full period; ~10 s of wall time for both flights): the
    # 20 s figures are in benchmarks/rotorpy_compare.py and hold the same way
    ref = Lemniscate()
    flown = ExternalPlant(RotorPyPlant.paper(), "moments", P.mass, P.gravity)
    peer = fly_se3control(RotorPyPlant.paper(), ref, duration=10.0,
                          **peer_start(flown, ref)).rmse_3d
    res = fly_mpc(flown, ref, 10.0)
    assert res.status.ok
    assert res.rmse_3d() <= peer, (res.rmse_3d(), peer)


def test_the_drag_is_identified_from_a_flight():
    # the learning layer's inner-loop model takes the drag from the flown data
    res = fly_mpc(VEHICLE, Lemniscate(), 20.0)
    d = identify_drag(res.states, np.vstack([res.inputs, res.inputs[-1:]]), P.mass,
                      P.gravity, 0.01)
    true = np.array(drag_from_vehicle(VEHICLE))
    # the fit also absorbs frame drag, translational lift and the 30 ms thrust lag
    assert np.all(np.abs(d - true) <= 0.15 * true), (d, true)


def test_body_rate_setpoints_on_rotorpy_keep_the_yaw_within_its_budget():
    # RotorPy's cmd_ctbr asks M = −k_w I (ω − ω_sp) and clips each rotor on its own: a
    # yaw-rate error the yaw authority cannot serve takes roll and pitch with it. Without the
    # cascade's yaw-rate budget mpc leaves the lemniscate within 3 s (measured: tilt beyond
    # 90° at 2.7 s); with it the flight completes with the yaw held within 15° (0.21 rad
    # measured)
    ref = Lemniscate()
    plant = ExternalPlant(RotorPyPlant(VEHICLE.to_rotorpy(k_w=12.0),
                                       input_arm_length=VEHICLE.input_arm_length,
                                       gravity=VEHICLE.gravity), "rates", P.mass, P.gravity)
    sc = Scenario(params=plant, reference=ref, grid=TimeGrid(duration=4.0))
    base = replace(mpc(False), output="rates")
    held = run_trial(sc, FeedbackController(ref, P, base, 0.01, "mpc", 4.0))
    assert held.status.ok and np.abs(held.states[:, 5]).max() < np.radians(15.0)
    lost = run_trial(sc, FeedbackController(ref, P, replace(base, yaw_budget_time=0.0), 0.01,
                                            "mpc", 4.0))
    assert not lost.status.ok
