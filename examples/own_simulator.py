"""Fly a quadilc controller on a simulator that is not quadilc's.

The simulator below is deliberately *different* from quadilc's built-in plant (the paper's
near-hover equations), the way a user's own simulator or vehicle would be:

* full rigid-body rotation: attitude as a rotation matrix, body angular rates p, q, r and
  Euler's equations ``I ω̇ = τ − ω × I ω`` (quadilc's plant integrates Euler-angle rates);
* four rotors placed and spinning as the conventions say, each with a first-order motor lag
  (20 ms) and clipped to ``[0, F_max]``; moments come from the rotor positions (``r × F``) and
  drag torques, not from quadilc's ``u`` directly;
* a vehicle 5 % heavier than the controller's model, linear air drag, and a steady wind
  force that is the same in every trial (the repeating error that learning removes);
* g = 9.81 m/s² (quadilc's default is the paper's 9.8), which the controller's model is told.

Only the three-call contract crosses between the two: ``begin_trial()``, then
``compute(t, state)`` once per control period with ``t`` counted from 0 in every trial, then
``end_trial()``. The state handed to ``compute`` is quadilc's 12-vector, so the example
converts body rates to Euler-angle rates (docs/conventions.md).

Run::

    python examples/own_simulator.py                 # 5 trials of 20 s, mpc-ilc
    python examples/own_simulator.py --duration 5 --trials 3
    python examples/own_simulator.py --rotorpy       # also on RotorPy, when it is installed

It prints the RMSE of every trial; with a learning controller it falls trial after trial.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TextIO

import numpy as np

from quadilc import Lemniscate, QuadrotorParams, make_controller
from quadilc.plant.flatness import thrust_and_attitude
from quadilc.references import Reference

CONTROL_PERIOD = 0.01  # s: the controller runs at 100 Hz
SUBSTEPS = 10  # the simulator integrates at 1 kHz


# ---- the conventions, as a user's simulator has to meet them -------------------------------

def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-world rotation ``R = Rz(ψ) Ry(θ) Rx(φ)`` (Z-Y-X Euler angles, rad)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(φ, θ, ψ) of a body-to-world rotation matrix, rad (|θ| < π/2)."""
    return (math.atan2(R[2, 1], R[2, 2]), -math.asin(max(-1.0, min(1.0, R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]))


def euler_to_body_rates(phi: float, theta: float, angle_rates: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) from Euler-angle rates (φ̇, θ̇, ψ̇), rad/s."""
    dphi, dtheta, dpsi = angle_rates
    s, c = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    return np.array([dphi - dpsi * st, dtheta * c + dpsi * s * ct, -dtheta * s + dpsi * c * ct])


def body_to_euler_rates(phi: float, theta: float, body_rates: np.ndarray) -> np.ndarray:
    """Euler-angle rates (φ̇, θ̇, ψ̇) from body rates (p, q, r), rad/s."""
    p, q, r = body_rates
    s, c, t = math.sin(phi), math.cos(phi), math.tan(theta)
    return np.array([p + (q * s + r * c) * t, q * c - r * s, (q * s + r * c) / math.cos(theta)])


#: Rotor positions in the body frame (x forward, y left, z up), as multiples of the arm
#: length: the "+" layout, rotor 1 front, 2 right, 3 back, 4 left.
ROTOR_POSITIONS = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0],
                            [0.0, 1.0, 0.0]])
#: Body-z reaction torque of each rotor per newton of thrust, in units of k: rotors 1 and 3
#: spin counter-clockwise seen from above (their drag turns the body clockwise, −z), rotors 2
#: and 4 clockwise (+z).
ROTOR_YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])


def rotor_forces_from_input(u: np.ndarray, k: float) -> np.ndarray:
    """Rotor thrusts F1..F4 (N) that make quadilc's ``u = [u1, u2, u3, u4]``:
    ``u1 = ΣF``, ``u2 = F4 − F2``, ``u3 = F3 − F1``, ``u4 = k (F2 + F4 − F1 − F3)``."""
    u1, u2, u3, u4 = u
    yaw = u4 / (4.0 * k)
    return np.array([u1 / 4 - u3 / 2 - yaw, u1 / 4 - u2 / 2 + yaw,
                     u1 / 4 + u3 / 2 - yaw, u1 / 4 + u2 / 2 + yaw])


def wrench_matrix(arm: float, k: float) -> np.ndarray:
    """``W`` (4, 4) with ``[thrust, τx, τy, τz] = W @ [F1 F2 F3 F4]`` (N, N·m; body frame),
    built from the rotor positions (``r × F``) and spin directions, not from quadilc's ``u``."""
    W = np.zeros((4, 4))
    for i, (r, s) in enumerate(zip(ROTOR_POSITIONS * arm, ROTOR_YAW_SIGNS, strict=True)):
        W[0, i] = 1.0  # thrust along body +z
        W[1:, i] = np.cross(r, [0.0, 0.0, 1.0])  # moment of a unit thrust at the rotor
        W[3, i] += s * k  # drag reaction of its spin
    return W


@dataclass(frozen=True)
class Start:
    """Where every trial starts: on the reference, moving with it, attitude and thrust
    consistent with its acceleration (so each trial starts the same, without a transient)."""

    position: np.ndarray  # m
    velocity: np.ndarray  # m/s
    angles: np.ndarray  # φ θ ψ, rad
    angle_rates: np.ndarray  # φ̇ θ̇ ψ̇, rad/s
    thrust: float  # N


def start_on(reference: Reference, mass: float, gravity: float) -> Start:
    """The :class:`Start` at t = 0 of ``reference`` for a vehicle of ``mass`` (kg)."""
    h = 1e-5  # attitude rates by a central difference of the inversion
    ref = reference.evaluate(np.array([-h, 0.0, h]))
    thrust, phi, theta = thrust_and_attitude(ref.acceleration, ref.yaw, mass, gravity)
    return Start(ref.position[1].copy(), ref.velocity[1].copy(),
                 np.array([phi[1], theta[1], ref.yaw[1]]),
                 np.array([(phi[2] - phi[0]) / (2 * h), (theta[2] - theta[0]) / (2 * h),
                           ref.yaw_rate[1]]), float(thrust[1]))


# ---- the user's simulator --------------------------------------------------------------------

@dataclass
class RigidBodyQuad:
    """A simple quadrotor simulator of its own: rigid body, rotor lag and limits, drag, wind.

    Attributes:
        mass: kg. inertia: (Ix, Iy, Iz), kg m². arm: m. k: yaw moment per newton, m.
        max_rotor_thrust: N. motor_lag: first-order time constant of each rotor, s.
        gravity: m/s². drag: linear air drag, N per m/s. wind: steady force, N (world).
    """

    mass: float = 0.8 * 1.05
    inertia: tuple[float, float, float] = (0.04212, 0.04212, 0.08255)
    arm: float = 0.12
    k: float = 0.016
    max_rotor_thrust: float = 2.5 * 0.8 * 9.81 / 4
    motor_lag: float = 0.02
    gravity: float = 9.81
    drag: float = 0.1
    wind: tuple[float, float, float] = (0.3, -0.2, 0.0)
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    body_rates: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotors: np.ndarray = field(default_factory=lambda: np.zeros(4))

    def reset(self, start: Start) -> None:
        """Put the vehicle at ``start``, rotors at the thrust it needs."""
        self.position = start.position.copy()
        self.velocity = start.velocity.copy()
        self.R = rotation_zyx(*start.angles)
        self.body_rates = euler_to_body_rates(start.angles[0], start.angles[1], start.angle_rates)
        self.rotors = np.full(4, start.thrust / 4)

    def measure(self) -> np.ndarray:
        """quadilc's state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]``: Euler angles and their *rates*."""
        phi, theta, psi = euler_zyx(self.R)
        return np.concatenate([self.position, [phi, theta, psi], self.velocity,
                               body_to_euler_rates(phi, theta, self.body_rates)])

    def step(self, u: np.ndarray, dt: float) -> None:
        """Hold quadilc's input ``u`` for ``dt`` seconds (semi-implicit Euler, 1 kHz)."""
        command = np.clip(rotor_forces_from_input(u, self.k), 0.0, self.max_rotor_thrust)
        h = dt / SUBSTEPS
        inertia = np.array(self.inertia)
        W = wrench_matrix(self.arm, self.k)
        external = np.array(self.wind) - np.array([0.0, 0.0, self.mass * self.gravity])
        for _ in range(SUBSTEPS):
            self.rotors += (command - self.rotors) * (h / self.motor_lag)
            thrust, *torque = W @ self.rotors
            force = self.R[:, 2] * thrust - self.drag * self.velocity + external
            self.velocity = self.velocity + h * force / self.mass
            self.position = self.position + h * self.velocity
            w = self.body_rates
            gyro = _cross(w, inertia * w)
            self.body_rates = w + h * (np.array(torque) - gyro) / inertia
            self.R = self.R @ _exp_so3(self.body_rates * h)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _exp_so3(v: np.ndarray) -> np.ndarray:
    """Rotation by the vector ``v`` (rad), Rodrigues' formula."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = v / angle
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


# ---- flying it --------------------------------------------------------------------------------

def controller_model() -> QuadrotorParams:
    """What the controller believes: the paper's vehicle, with this simulator's gravity."""
    return replace(QuadrotorParams.paper(), gravity=9.81)


def warm_up(name: str, reference: Reference, model: QuadrotorParams) -> float:
    """Compile quadilc's kernels with a throwaway controller; returns the seconds it took.

    The first ``compute()`` and ``end_trial()`` of a process compile (or load from the disk
    cache) numba kernels; a real-time loop must not pay that in its first period. The
    controller used here is discarded so that it teaches the real one nothing.
    """
    start = time.perf_counter()
    ctl = make_controller(name, reference, model, CONTROL_PERIOD, duration=0.5)
    ctl.begin_trial()
    sim = RigidBodyQuad()
    sim.reset(start_on(reference, sim.mass, sim.gravity))
    for k in range(50):
        sim.step(ctl.compute(k * CONTROL_PERIOD, sim.measure()), CONTROL_PERIOD)
    ctl.end_trial()
    return time.perf_counter() - start


def fly(controller: str = "mpc-ilc", duration: float = 20.0, trials: int = 5,
        simulator: str = "own", out: TextIO | None = None) -> list[float]:
    """Fly ``trials`` trials of ``duration`` s on ``simulator`` ("own" or "rotorpy"); prints
    one line per trial to ``out`` (default stdout) and returns the 3-D RMSE of each, m."""
    out = sys.stdout if out is None else out
    reference = Lemniscate()
    model = controller_model()
    ctl = make_controller(controller, reference, model, CONTROL_PERIOD, duration)
    steps = int(round(duration / CONTROL_PERIOD))
    times = np.arange(steps + 1) * CONTROL_PERIOD
    desired = reference.evaluate(times)
    if simulator == "rotorpy":
        sim: RigidBodyQuad | RotorPyQuad = RotorPyQuad(model)
    else:
        sim = RigidBodyQuad()
    start = start_on(reference, sim.mass, sim.gravity)
    rmses = []
    for j in range(trials):
        sim.reset(start)
        flown = np.empty((steps + 1, 3))
        flown[0] = sim.position
        began = time.perf_counter()
        ctl.begin_trial()
        for k in range(steps):
            u = ctl.compute(k * CONTROL_PERIOD, sim.measure())  # t from 0 in every trial
            sim.step(u, CONTROL_PERIOD)
            flown[k + 1] = sim.position
            if not np.all(np.isfinite(flown[k + 1])):
                raise RuntimeError(f"trial {j + 1}: the simulator diverged at t = "
                                   f"{times[k + 1]:.2f} s")
        ctl.end_trial()  # learning happens here, between trials
        err = flown - desired.position
        axis = np.sqrt(np.mean(err ** 2, axis=0))
        rmse = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
        rmses.append(rmse)
        print(f"{simulator:>8} {controller} trial {j + 1}: RMSE x {axis[0]:.4f} y {axis[1]:.4f} "
              f"z {axis[2]:.4f} 3-D {rmse:.4f} m ({time.perf_counter() - began:.1f} s)",
              file=out)
    return rmses


class RotorPyQuad:
    """RotorPy's multirotor (``pip install rotorpy``) behind the same reset/measure/step.

    RotorPy keeps attitude as a quaternion (scalar last) with body rates, puts its rotors in
    an "x" layout, integrates with ``solve_ivp`` and models rotor drag and motor lag. It
    accepts a collective thrust and body moments (its ``cmd_ctbm`` abstraction) and
    allocates them to its own rotors, so quadilc's input maps as thrust ``u1`` and moments
    ``(l·u2, l·u3, u4)``. The vehicle is the paper's (mass, inertia, arm) with rotor limits
    at thrust-to-weight 2.5.
    """

    gravity = 9.81  # RotorPy's

    def __init__(self, model: QuadrotorParams):
        from rotorpy.vehicles.multirotor import Multirotor

        self.params = _rotorpy_params(model)
        self.mass = model.mass
        self.arm = model.arm_length
        self.vehicle = Multirotor(self.params, control_abstraction="cmd_ctbm")
        self.state: dict[str, np.ndarray] = {}

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.state["x"], dtype=float)

    def reset(self, start: Start) -> None:
        from scipy.spatial.transform import Rotation

        R = rotation_zyx(*start.angles)
        speed = math.sqrt(start.thrust / 4 / self.params["k_eta"])
        self.state = {"x": start.position.copy(), "v": start.velocity.copy(),
                      "q": Rotation.from_matrix(R).as_quat(),
                      "w": euler_to_body_rates(start.angles[0], start.angles[1], start.angle_rates),
                      "wind": np.zeros(3), "rotor_speeds": np.full(4, speed)}

    def measure(self) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        phi, theta, psi = euler_zyx(Rotation.from_quat(self.state["q"]).as_matrix())
        return np.concatenate([self.state["x"], [phi, theta, psi], self.state["v"],
                               body_to_euler_rates(phi, theta, np.asarray(self.state["w"]))])

    def step(self, u: np.ndarray, dt: float) -> None:
        control = {"cmd_thrust": float(u[0]),
                   "cmd_moment": np.array([self.arm * u[1], self.arm * u[2], u[3]])}
        self.state = self.vehicle.step(self.state, control, dt)


def _rotorpy_params(model: QuadrotorParams) -> dict:  # type: ignore[type-arg]
    """RotorPy's parameter dictionary for the paper's vehicle on RotorPy's "x" geometry."""
    from rotorpy.vehicles.crazyflie_params import quad_params

    p = dict(quad_params)
    d = model.arm_length / math.sqrt(2)
    f_max = 2.5 * model.mass * 9.81 / 4
    p.update({"mass": model.mass, "Ixx": model.Ix, "Iyy": model.Iy, "Izz": model.Iz,
              "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
              "rotor_pos": {"r1": np.array([d, d, 0.0]), "r2": np.array([d, -d, 0.0]),
                            "r3": np.array([-d, -d, 0.0]), "r4": np.array([-d, d, 0.0])},
              "k_m": model.yaw_moment_coefficient * quad_params["k_eta"],
              "rotor_speed_max": math.sqrt(f_max / quad_params["k_eta"]),
              "tau_m": 0.02})
    return p


def main(argv: Sequence[str] | None = None) -> dict[str, list[float]]:
    """Run from the command line; returns the 3-D RMSE per trial (m) of each simulator flown."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="mpc-ilc", help="registry name (default mpc-ilc)")
    ap.add_argument("--duration", type=float, default=20.0, help="trial length, s (default 20)")
    ap.add_argument("--trials", type=int, default=5, help="number of trials (default 5)")
    ap.add_argument("--rotorpy", action="store_true",
                    help="also fly RotorPy's multirotor (skipped when rotorpy is not installed)")
    args = ap.parse_args(argv)
    if not args.duration > 0:
        ap.error(f"--duration: must be > 0 s, got {args.duration}")
    if args.trials < 1:
        ap.error(f"--trials: must be >= 1, got {args.trials}")
    seconds = warm_up(args.controller, Lemniscate(), controller_model())
    print(f"warm-up: {seconds:.1f} s (kernels compile on a first run, then load from the cache)")
    out = {"own": fly(args.controller, args.duration, args.trials)}
    if args.rotorpy:
        try:
            import rotorpy  # noqa: F401
        except ImportError:
            print("rotorpy is not installed (pip install rotorpy): skipped", file=sys.stderr)
        else:
            out["rotorpy"] = fly(args.controller, args.duration, args.trials, "rotorpy")
    return out


if __name__ == "__main__":
    main()
