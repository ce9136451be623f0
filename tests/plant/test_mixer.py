"""Priority allocation: the feasible input closest to the command, thrust first, then roll
and pitch (direction kept), then yaw; and it says when it had to cut."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadilc.plant.mixer import allocate_with_priority, mixer_matrix, rotor_forces
from quadilc.plant.params import QuadrotorParams

P = QuadrotorParams.paper()
K, F_MIN, F_MAX = P.yaw_moment_coefficient, P.min_rotor_thrust, P.max_rotor_thrust
#: the paper's rotors (0 to F_max) and rotors that cannot stop (a floor above 0)
RANGES = [(F_MIN, F_MAX), (0.6, 3.5)]
commands = arrays(float, 4, elements=st.floats(-40, 40, allow_nan=False))


def _allocate(u, f_min=F_MIN, f_max=F_MAX):
    out = np.empty(4)
    ok = allocate_with_priority(np.asarray(u, dtype=float), K, f_min, f_max, out)
    return out, ok


def _fits(u, tol=1e-9, f_min=F_MIN, f_max=F_MAX):
    f = rotor_forces(u, P)
    return bool(np.all(f >= f_min - tol) and np.all(f <= f_max + tol))


@pytest.mark.parametrize("f_min,f_max", RANGES)
@settings(max_examples=150, deadline=None)
@given(u=commands)
@example(u=np.array([8.0, 0.0, 0.0, 0.5]))  # yaw alone beyond what the rotors can give
@example(u=np.array([8.0, 0.0, 0.0, -0.5]))
@example(u=np.array([8.0, 0.3, -0.2, 0.4]))  # roll and pitch leave little yaw authority
@example(u=np.array([15.0, 3.0, 3.0, 0.0]))  # near full thrust with large moments
@example(u=np.array([1.0, 0.5, -0.5, 0.01]))  # below the rotors' floor
@example(u=np.array([3.0, 5e-324, 3.0, 3.0]))  # a subnormal roll moment beside a cut pitch
def test_allocation_fits_the_rotors_keeps_priorities_and_says_when_it_cut(f_min, f_max, u):
    out, ok = _allocate(u, f_min, f_max)
    assert _fits(out, 1e-9, f_min, f_max)
    assert ok == np.array_equal(out, u)
    if _fits(u, -1e-9, f_min, f_max):  # well inside the rotor range: nothing to cut
        assert ok
    if not _fits(u, 1e-9, f_min, f_max):  # well outside: cut, and said so
        assert not ok
    # thrust is clipped to what four rotors give, never traded for a moment
    assert out[0] == np.clip(u[0], 4 * f_min, 4 * f_max)
    # roll and pitch are scaled together (same direction), yaw on its own; never grown.
    # A scale is read only off moments above 1e-9 (a subnormal one rounds to 0 when cut).
    def scale(i):
        return out[i] / u[i] if abs(u[i]) > 1e-9 else np.nan

    s = np.array([scale(1), scale(2)])
    s = s[np.isfinite(s)]
    assert np.all((s >= -1e-12) & (s <= 1 + 1e-12))
    assert np.allclose(s, s[0] if s.size else 0.0, atol=1e-12)
    yaw = scale(3)
    assert np.isnan(yaw) or 0.0 <= yaw <= 1.0 + 1e-12


@pytest.mark.parametrize("f_min,f_max", RANGES)
@pytest.mark.parametrize("axis", [1, 2, 3])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_cut_moment_uses_all_the_authority_left(f_min, f_max, axis, sign):
    u = np.array([P.weight, 0.0, 0.0, 0.0])
    u[axis] = sign * 50.0  # far beyond the rotors
    out, ok = _allocate(u, f_min, f_max)
    assert not ok
    f = rotor_forces(out, P)
    # the largest feasible moment in that direction: some rotor at a bound
    assert np.isclose(f.max(), f_max) or np.isclose(f.min(), f_min)
    assert np.sign(out[axis]) == sign and out[0] == P.weight
    bigger = out.copy()
    bigger[axis] *= 1.01
    assert not _fits(bigger, 1e-9, f_min, f_max)


def test_yaw_gets_what_roll_and_pitch_leave():
    u = np.array([P.weight, 0.4, -0.3, 1.0])
    out, ok = _allocate(u)
    assert not ok and out[1] == u[1] and out[2] == u[2]  # roll/pitch fit: kept whole
    assert 0 < out[3] < u[3]
    bigger = out.copy()
    bigger[3] *= 1.01
    assert not _fits(bigger)


def test_mixer_and_rotor_forces_are_inverse():
    u = np.array([9.0, 0.3, -0.2, 0.01])
    assert np.allclose(mixer_matrix(K) @ rotor_forces(u, P), u)
