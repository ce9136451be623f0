"""The examples run, and the conventions they (and docs/conventions.md) state hold in the code."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.mixer import input_from_forces
from quadilc.plant.params import QuadrotorParams

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while it loads
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def own():
    return load("own_simulator")


def falls(rmse):
    """Learning removes at least half the first trial's error within two updates, and every
    update helps."""
    return all(b < a for a, b in zip(rmse, rmse[1:], strict=False)) and rmse[-1] < 0.5 * rmse[0]


def test_own_simulator_example_learns(own, capsys):
    rmse = own.main(["--duration", "4", "--trials", "3"])["own"]
    assert len(rmse) == 3 and falls(rmse), rmse
    out = capsys.readouterr().out
    assert out.count("own mpc-ilc trial") == 3 and "warm-up" in out


def test_own_simulator_example_on_rotorpy(own, capsys):
    pytest.importorskip("rotorpy")
    rmse = own.main(["--duration", "4", "--trials", "3", "--rotorpy"])["rotorpy"]
    assert falls(rmse), rmse


def test_example_rejects_bad_arguments(own, capsys):
    with pytest.raises(SystemExit) as exc:
        own.main(["--duration", "-1"])
    assert exc.value.code == 2 and "--duration" in capsys.readouterr().err


# ---- the conventions (docs/conventions.md), checked against the code

def test_rotor_layout_and_spin_give_the_papers_inputs(own):
    """Rotors on the body axes (1 front +x, 2 right −y, 3 back −x, 4 left +y), thrust along
    body +z, rotors 2 and 4 turning the body +z by their drag: the wrench of any rotor
    forces is quadilc's [u1, l·u2, l·u3, u4]."""
    p = QuadrotorParams.paper()
    rng = np.random.default_rng(0)
    W = own.wrench_matrix(p.arm_length, p.yaw_moment_coefficient)
    for forces in rng.uniform(0.0, 4.0, size=(20, 4)):
        u = input_from_forces(forces, p)
        assert np.allclose(W @ forces, [u[0], p.arm_length * u[1], p.arm_length * u[2], u[3]])
        assert np.allclose(own.rotor_forces_from_input(u, p.yaw_moment_coefficient), forces)


def test_positive_inputs_turn_the_vehicle_as_stated():
    """At hover attitude: u2 > 0 rolls +φ, u3 > 0 pitches +θ, u4 > 0 yaws +ψ
    (counter-clockwise seen from above); +θ tilts thrust to +x, +φ to −y."""
    p = QuadrotorParams.paper_literal()
    q = Quadrotor(p)
    hover = q.hover_input()
    for k, axis in ((1, 9), (2, 10), (3, 11)):
        u = hover.copy()
        u[k] = 0.1
        d = q.derivatives(np.zeros(12), u)
        assert d[axis] > 0 and np.allclose(np.delete(d[9:], axis - 9), 0)
    tilted = np.zeros(12)
    tilted[4] = 0.1  # θ
    assert q.derivatives(tilted, hover)[6] > 0
    tilted[4], tilted[3] = 0.0, 0.1  # φ
    assert q.derivatives(tilted, hover)[7] < 0


def test_attitude_is_z_y_x_euler_and_gravity_is_9_8(own):
    p = QuadrotorParams.paper_literal()
    q = Quadrotor(p)
    assert p.gravity == 9.8
    rng = np.random.default_rng(1)
    for phi, theta, psi in rng.uniform(-0.6, 0.6, size=(10, 3)):
        R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # intrinsic Z, Y', X''
        assert np.allclose(own.rotation_zyx(phi, theta, psi), R)
        assert np.allclose(own.euler_zyx(R), (phi, theta, psi))
        x = np.zeros(12)
        x[3:6] = phi, theta, psi
        u1 = 9.0
        acc = q.derivatives(x, np.array([u1, 0, 0, 0]))[6:9]
        assert np.allclose(acc, R[:, 2] * u1 / p.mass - [0, 0, p.gravity])  # thrust on body +z


def test_state_holds_euler_angle_rates_and_the_conversion_to_body_rates(own):
    """The body rates from the documented formula match R(t)ᵀ Ṙ(t) along a trajectory of
    Euler angles; they differ from the Euler-angle rates once the vehicle is tilted."""
    h = 1e-6

    def angles(t):
        return np.array([0.3 * math.sin(t), -0.4 * math.cos(1.3 * t), 0.8 * t])

    for t in (0.2, 1.0, 2.5):
        a = angles(t)
        rates = (angles(t + h) - angles(t - h)) / (2 * h)
        R = own.rotation_zyx(*a)
        Rdot = (own.rotation_zyx(*angles(t + h)) - own.rotation_zyx(*angles(t - h))) / (2 * h)
        S = R.T @ Rdot  # skew matrix of the body rates
        body = np.array([S[2, 1], S[0, 2], S[1, 0]])
        assert np.allclose(own.euler_to_body_rates(a[0], a[1], rates), body, atol=1e-6)
        assert np.allclose(own.body_to_euler_rates(a[0], a[1], body), rates, atol=1e-6)
        assert not np.allclose(body, rates, atol=1e-2)


def test_ned_frd_to_quadilc_frames(own):
    """World (N, −E, −D) and body (F, −R, −D): φ kept, θ and ψ negated, (p, −q, −r)."""
    D = np.diag([1.0, -1.0, -1.0])
    rng = np.random.default_rng(2)
    for phi, theta, psi in rng.uniform(-0.6, 0.6, size=(10, 3)):
        R_frd = own.rotation_zyx(phi, theta, psi)  # FRD body to NED world, the same Z-Y-X
        assert np.allclose(D @ R_frd @ D, own.rotation_zyx(phi, -theta, -psi))
    w = rng.normal(size=3)  # a body rate in FRD is the vector D w in FLU
    assert np.allclose(D @ w, [w[0], -w[1], -w[2]])
