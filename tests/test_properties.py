"""Property-based tests over the public API (hypothesis)."""

import copy
import re
import tomllib
from pathlib import Path

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadilc.control.qp import QP_SOLVED, DenseQP
from quadilc.disturbances import DrydenGust, PaperDisturbance
from quadilc.experiments.config import ConfigError, parse_config
from quadilc.learning.laws import LearningStep, PDLeadLaw, SMCILCLaw, TrialRecord
from quadilc.plant.dynamics import Quadrotor
from quadilc.plant.mixer import allocate, rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle, Lemniscate

P = QuadrotorParams.paper()
QUAD = Quadrotor(P)
FAST = settings(max_examples=40, deadline=None)
finite = st.floats(-10, 10, allow_nan=False)


@FAST
@given(arrays(float, 12, elements=finite), arrays(float, 4, elements=finite),
       arrays(float, 6, elements=finite))
def test_plant_derivatives_are_finite_and_batch_equals_single(x, u, d):
    single = QUAD.derivatives(x, u, d)
    assert np.all(np.isfinite(single))
    batch = QUAD.derivatives(np.stack([x, x]), np.stack([u, u]), d)
    assert np.array_equal(batch[0], single) and np.array_equal(batch[1], single)
    assert np.array_equal(single[:6], x[6:])  # kinematics: positions move with velocities


@FAST
@given(st.floats(-np.pi, np.pi))
def test_level_hover_is_an_equilibrium_at_any_yaw(yaw):
    x = np.zeros(12)
    x[5] = yaw
    assert np.allclose(QUAD.derivatives(x, QUAD.hover_input()), 0.0, atol=1e-12)


@FAST
@given(arrays(float, 4, elements=st.floats(-50, 50, allow_nan=False)))
def test_allocation_always_fits_the_rotors(u):
    f = rotor_forces(allocate(u, P), P)
    assert np.all(f >= -1e-9) and np.all(f <= P.max_rotor_thrust + 1e-9)


@FAST
@given(st.floats(0.5, 8), st.floats(0.5, 8), st.floats(0.1, 2), st.floats(0.05, 2),
       st.floats(0, 30))
def test_lemniscate_velocity_is_the_derivative_of_position(a, b, c, omega, t):
    ref = Lemniscate(a=a, b=b, c=c, omega=omega)
    h = 1e-5
    fd = (ref.evaluate(t + h).position - ref.evaluate(t - h).position) / (2 * h)
    assert np.allclose(ref.evaluate(t).velocity, fd, rtol=1e-5, atol=1e-6)


@FAST
@given(st.floats(0.1, 5), st.floats(0.05, 3), st.floats(0, 20))
def test_circle_stays_on_its_radius(radius, omega, t):
    p = Circle(radius=radius, omega=omega).evaluate(t).position[0]
    assert abs(np.hypot(p[0], p[1]) - radius) < 1e-9


@FAST
@given(arrays(float, 6, elements=st.floats(0, 2)), st.floats(0, 3))
def test_paper_disturbance_is_linear_in_its_gains(gains, t):
    one = PaperDisturbance(gains=(1.0,) * 6).realize(np.array([t]))[0]
    assert np.allclose(PaperDisturbance(gains=tuple(gains)).realize(np.array([t]))[0],
                       gains * one)


@FAST
@given(st.integers(0, 2**31), st.integers(0, 50))
def test_gusts_reproduce_from_their_seed(seed, trial):
    t = np.arange(200) * 0.01
    g = DrydenGust(intensity=1.0, seed=seed)
    assert np.array_equal(g.realize(t, trial), g.realize(t, trial))


@FAST
@given(arrays(float, 3, elements=st.floats(-5, 5)), arrays(float, 3, elements=st.floats(0.1, 2)))
def test_qp_solution_is_feasible_and_no_worse_than_the_clipped_point(f, bound):
    h = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 1.5]])
    a = np.vstack([np.eye(3), -np.eye(3)])
    b = np.concatenate([bound, bound])
    sol = DenseQP(h, a).solve(f, b)
    assert sol.status == QP_SOLVED
    assert np.all(a @ sol.z <= b + 1e-9)
    clipped = np.clip(np.linalg.solve(h, -f), -bound, bound)

    def cost(z):
        return 0.5 * z @ h @ z + f @ z

    assert cost(sol.z) <= cost(clipped) + 1e-12


@FAST
@given(arrays(float, (21, 3), elements=st.floats(-1, 1)),
       arrays(float, (21, 3), elements=st.floats(-1, 1)))
def test_model_free_laws_keep_shape_and_finiteness(err, rate):
    rec = TrialRecord(states=np.zeros((20, 12)), controller_states=np.zeros((20, 37)),
                      feedforward=np.zeros((20, 3)), error=err, error_rate=rate,
                      control_period=0.01)
    for law in (PDLeadLaw(), SMCILCLaw()):
        out = law.update(np.zeros((20, 3)), rec, LearningStep.first()).feedforward
        assert out.shape == (20, 3) and np.all(np.isfinite(out))


RAW = tomllib.loads((Path(__file__).resolve().parents[1] / "configs" / "paper.toml").read_text())
junk = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                 st.booleans(), st.integers(-10**6, 10**6), st.lists(st.integers(), max_size=3))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([("grid", "duration"), ("grid", "control_period"),
                        ("grid", "plant_substeps"), ("vehicle", "thrust_to_weight"),
                        ("experiment", "trials"), ("disturbance", "gains"),
                        ("grid", "initial"), ("bounds", "max_tilt"),
                        ("bounds", "stop_distance"), ("limits", "max_steps"),
                        ("limits", "max_memory_gb"), ("experiment", "seed"),
                        ("autopilot", "rate_hz")]), junk)
# duration / period overflows to inf: once an OverflowError from TimeGrid (issue 18)
@example(("grid", "duration"), 1.797693134862316e306)
@example(("grid", "duration"), float("inf"))
@example(("grid", "control_period"), 5e-324)
# the autopilot's period 1 / (rate plant_dt): once ZeroDivisionError, then OverflowError
@example(("autopilot", "rate_hz"), 5e-324)
@example(("autopilot", "rate_hz"), 1e-310)
def test_config_loader_only_ever_raises_config_errors(key, value):
    doc = copy.deepcopy(RAW)
    doc.setdefault(key[0], {})[key[1]] = value
    try:
        parse_config(doc)
    except ConfigError as exc:
        # one line that starts with the dotted key it is about (a cross-field conflict may
        # name the other field, e.g. a period that no longer divides the duration)
        msg = str(exc)
        assert "\n" not in msg and re.match(r"^[\w.\[\]]+: ", msg), msg


def test_a_duration_whose_step_count_overflows_names_grid_duration():
    doc = copy.deepcopy(RAW)
    doc["grid"]["duration"] = 1.797693134862316e306
    try:
        parse_config(doc)
    except ConfigError as exc:
        assert str(exc).startswith("grid.duration: ") and "max_steps" in str(exc)
    else:
        raise AssertionError("accepted")
