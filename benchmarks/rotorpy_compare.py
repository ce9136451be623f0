"""mpc against RotorPy's own SE3Control, on RotorPy's plant and on the built-in rigid body.

Same vehicle (the paper's: 0.8 kg, l = 0.12 m, + layout, thrust-to-weight 2.5, 30 ms rotor
lag, RotorPy-style aerodynamics), same start (on the reference, in the trim of the vehicle's
drag), same trajectory, same 100 Hz control period and 1 ms plant steps, no wind or
disturbance, every row measured in this run. Rows:

- ``se3control``: RotorPy 3.0.0's ``SE3Control`` (``fly_se3control``, the documented peer);
- ``mpc``: the registry's ``mpc`` as it ships (the paper model, no drag model);
- ``mpc+drag``: the same MPC with the body-frame linear drag of the vehicle description
  (``drag_from_vehicle``: 4 Ω_hover (k_d, k_d, k_z) / m), fed forward and predicted.

    PYTHONPATH=src python benchmarks/rotorpy_compare.py [--duration 20] [--plants rotorpy
        rigid-body] [--references lemniscate circle figure8]

RotorPy is integrated by scipy in Python (about 5 ms per control period); the rigid body is
compiled. Needs ``pip install 'quadilc[rotorpy]'``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from typing import Any

import numpy as np

from quadilc.control.controllers import CascadeSettings, FeedbackController, drag_from_vehicle
from quadilc.experiments.registry import FEEDBACK
from quadilc.plant.params import QuadrotorParams
from quadilc.plant.rigid_body import RigidBodyParams
from quadilc.plant.rotorpy_backend import CompiledPeerPlant, RotorPyPlant, fly_se3control
from quadilc.references import Reference
from quadilc.references.trajectories import Circle, FigureEight, Lemniscate
from quadilc.sim.external import ExternalPlant
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, initial_rotor_forces, initial_state, run_trial

REFERENCES: dict[str, Reference] = {"lemniscate": Lemniscate(), "circle": Circle(),
                                    "figure8": FigureEight()}
PLANTS = ("rotorpy", "rigid-body")


def mpc_settings(vehicle: RigidBodyParams | None) -> CascadeSettings:
    """The registry's mpc; with ``vehicle`` given, its drag model from that description."""
    base = FEEDBACK["mpc"]
    assert isinstance(base, CascadeSettings)
    return base if vehicle is None else replace(base, drag=drag_from_vehicle(vehicle))


def fly(plant: str, reference: Reference, duration: float, model: QuadrotorParams,
        vehicle: RigidBodyParams) -> dict[str, float]:
    """3-D RMSE (m) of SE3Control, mpc and mpc+drag on one plant and reference."""
    grid = TimeGrid(duration=duration)
    peer: Any
    if plant == "rotorpy":
        rp = RotorPyPlant.paper()
        flown: Any = ExternalPlant(rp, "moments", model.mass, model.gravity)
        peer = RotorPyPlant.paper()
    else:
        flown = vehicle
        peer = CompiledPeerPlant(vehicle)
    # the start every controller flies from: on the reference in the trim of the vehicle's
    # drag, its rotors at the thrust that holds it (plant/trim.py)
    start = initial_state(flown, reference, "reference")
    speeds = np.sqrt(initial_rotor_forces(flown, reference, start, "reference")
                     / vehicle.thrust_coefficient)
    out = {"se3control": fly_se3control(peer, reference, start, duration=duration,
                                        start_rotor_speeds=speeds).rmse_3d}
    scenario = Scenario(params=flown, reference=reference, grid=grid)
    for name, settings in (("mpc", mpc_settings(None)), ("mpc+drag", mpc_settings(vehicle))):
        ctl = FeedbackController(reference, model, settings, grid.control_period, "mpc",
                                 duration)
        result = run_trial(scenario, ctl)
        out[name] = result.rmse_3d() if result.status.ok else float("nan")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--plants", nargs="+", choices=PLANTS, default=list(PLANTS))
    ap.add_argument("--references", nargs="+", choices=tuple(REFERENCES),
                    default=list(REFERENCES))
    args = ap.parse_args(argv)
    model = QuadrotorParams.paper()
    vehicle = RigidBodyParams.from_quadrotor(model, motor_time_constant=0.03)
    print(f"3-D RMSE (m), {args.duration:g} s, paper vehicle, start on the reference")
    print(f"{'plant':12s}{'reference':12s}{'se3control':>12s}{'mpc':>10s}{'mpc+drag':>10s}"
          f"{'wall s':>9s}")
    for plant in args.plants:
        for ref in args.references:
            t0 = time.perf_counter()
            r = fly(plant, REFERENCES[ref], args.duration, model, vehicle)
            print(f"{plant:12s}{ref:12s}{r['se3control']:12.4f}{r['mpc']:10.4f}"
                  f"{r['mpc+drag']:10.4f}{time.perf_counter() - t0:9.1f}", flush=True)


if __name__ == "__main__":
    main()
