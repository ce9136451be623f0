"""Every registered controller at the Python boundary of the contract (issue: nothing silent).

Shapes, dtypes, NaN, huge values and times are drawn by Hypothesis; each call either returns
a finite input within the rotor limits or raises one clear ValueError / RuntimeError.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from quadilc.experiments.registry import CONTROLLERS, make_controller
from quadilc.plant.mixer import rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle, Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()
DURATION = 1.0
_BUILT = {name: make_controller(name, Circle(), P, duration=DURATION) for name in CONTROLLERS}


def hover_state():
    x = np.zeros(12)
    x[:3] = Circle().evaluate(0.0).position[0]
    return x


@pytest.mark.parametrize("name", CONTROLLERS)
def test_call_order_is_enforced(name):
    ctl = make_controller(name, Circle(), P, duration=DURATION)
    with pytest.raises(RuntimeError, match="begin_trial"):
        ctl.compute(0.0, hover_state())
    ctl.begin_trial()
    ctl.compute(0.0, hover_state())
    with pytest.raises(ValueError, match="not after"):
        ctl.compute(0.0, hover_state())  # the same period twice
    ctl.compute(0.03, hover_state())
    with pytest.raises(ValueError, match="not after"):
        ctl.compute(0.02, hover_state())  # backwards
    ctl.end_trial()
    with pytest.raises(RuntimeError, match="end_trial"):
        ctl.end_trial()  # a second end_trial would learn twice from one trial
    with pytest.raises(RuntimeError, match="begin_trial"):
        ctl.compute(0.04, hover_state())


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("t", [1e6, 1e4, DURATION, -0.02, float("nan"), float("inf")])
def test_times_outside_the_trial_are_refused_without_allocating(name, t):
    ctl = make_controller(name, Circle(), P, duration=DURATION)
    ctl.begin_trial()
    with pytest.raises(ValueError, match="^t: "):
        ctl.compute(t, hover_state())


@pytest.mark.parametrize("name", CONTROLLERS)
@pytest.mark.parametrize("state", [np.zeros(11), np.zeros((12, 1)), np.zeros((2, 12)),
                                   "hover", None, np.zeros(13)], ids=str)
def test_a_state_of_the_wrong_shape_or_type_is_refused(name, state):
    ctl = make_controller(name, Circle(), P, duration=DURATION)
    ctl.begin_trial()
    with pytest.raises(ValueError, match="^state: "):
        ctl.compute(0.0, state)
    # a refused call does not use up its period: the caller retries it
    assert np.all(np.isfinite(ctl.compute(0.0, hover_state())))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(CONTROLLERS),
       state=st.one_of(
           arrays(np.float64, 12, elements=st.floats(-1e3, 1e3) | st.just(np.nan)),
           arrays(st.sampled_from([np.int64, np.float32, np.bool_]), 12),
           arrays(np.float64, array_shapes(max_dims=2, max_side=13),
                  elements=st.floats(allow_nan=True, allow_infinity=True))),
       t=st.floats(allow_nan=True, allow_infinity=True) | st.floats(0.0, DURATION))
def test_any_input_gives_a_finite_command_or_one_clear_error(name, state, t):
    ctl = _BUILT[name]
    ctl.begin_trial()
    try:
        u = ctl.compute(t, state)
    except (ValueError, RuntimeError) as exc:
        assert "\n" not in str(exc) and str(exc).split(":")[0] in ("t", "state", "compute")
        return
    finally:
        ctl.end_trial()
    assert np.shape(state) == (12,) and -0.005 <= t < DURATION + 0.005
    if np.all(np.abs(np.asarray(state, dtype=float)) < 1e3) or np.any(np.isnan(state)):
        assert u.shape == (4,) and np.all(np.isfinite(u))
        f = rotor_forces(u, P)
        assert f.min() >= -1e-9 and f.max() <= P.max_rotor_thrust + 1e-9


def test_a_controller_built_for_another_flight_is_refused():
    sc = Scenario(P, Circle(), grid=TimeGrid(DURATION, 0.01, 10))
    with pytest.raises(ValueError, match="built for"):
        run_trial(sc, make_controller("mpc", Lemniscate(), P, duration=DURATION))
    with pytest.raises(ValueError, match="trials"):
        run_trial(sc, make_controller("mpc-ilc", Circle(), P, duration=2 * DURATION))
    with pytest.raises(ValueError, match="control period"):
        run_trial(sc, make_controller("pid", Circle(), P, control_period=0.02,
                                      duration=DURATION))


def test_counting_a_trial_at_once_equals_counting_its_steps():
    from quadilc.control.base import ControlDiagnostics

    flags = np.random.default_rng(0).integers(0, 16, size=300)
    one, many = ControlDiagnostics(), ControlDiagnostics()
    for f in flags:
        one.count(int(f))
    many.count_all(flags)
    assert one == many and many.slack_steps > 0 and many.qp_failures > 0


def test_a_time_so_large_its_period_overflows_is_refused_in_one_line():
    ctl = make_controller("mpc", Lemniscate(), QuadrotorParams.paper(), 0.01, DURATION)
    ctl.begin_trial()
    with pytest.raises(ValueError, match="beyond the trial"):
        ctl.compute(1.797693134862316e306, np.zeros(12))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_help_on_what_a_user_holds_gives_units_and_shapes(name):
    ctl = _BUILT[name]
    doc = type(ctl).compute.__doc__ or ""
    assert "(12,)" in doc and "(4,)" in doc and "rad/s" in doc and "N·m" in doc
    for method in ("begin_trial", "end_trial"):
        assert getattr(type(ctl), method).__doc__, method


def test_a_duration_that_is_not_whole_periods_is_refused_as_the_grid_refuses_it():
    with pytest.raises(ValueError, match=r"^duration: 1.005 s is not a whole number"):
        make_controller("mpc", Circle(), P, duration=1.005)
    with pytest.raises(ValueError, match=r"^duration: 1.005 s is not a whole number"):
        TimeGrid(duration=1.005)
