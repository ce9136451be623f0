"""The exact sensitivities behind the lifted model: the QP's solution differentiated through
its active set equals re-solving, and the closed-loop period's Jacobian built on it equals
finite differences of the whole period, with constraints active."""

import numba
import numpy as np
import pytest

from quadilc.control.base import controller_step
from quadilc.control.mpc import MPCSettings, axis_mpc_gradient, build_axis_mpc, solve_axis_mpc
from quadilc.control.qp import DenseQP, free_derivative, free_set_holds, solution_derivative
from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning import lifted
from quadilc.learning.controller import LearningController
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial


def _random_qp(rng, n=6, m=20):
    g = rng.normal(size=(n, n))
    h = g @ g.T + np.eye(n)
    a = rng.normal(size=(m, n))
    # z = 0 is strictly feasible; a large linear cost pushes the optimum onto several rows
    return h, a, 3.0 * rng.normal(size=n), rng.uniform(0.1, 1.0, size=m)


@pytest.mark.parametrize("seed", range(6))
def test_qp_solution_derivative_equals_resolving(seed):
    rng = np.random.default_rng(seed)
    h, a, f, b = _random_qp(rng)
    qp = DenseQP(h, a)
    sol = qp.solve(f, b)
    assert sol.ok and sol.active.any()  # constraints active: the case that matters
    df, db = rng.normal(size=(6, 3)), rng.normal(size=(20, 3))
    dz = np.zeros((6, 3))
    assert solution_derivative(qp.data, b, df, db, np.full(3, 1e-6), dz)
    eps = 1e-7
    for c in range(3):
        up = qp.solve(f + eps * df[:, c], b + eps * db[:, c]).z
        down = qp.solve(f - eps * df[:, c], b - eps * db[:, c]).z
        np.testing.assert_allclose(dz[:, c], (up - down) / (2 * eps), rtol=0,
                                   atol=1e-6 * max(1.0, np.abs(dz).max()))


def test_qp_solution_derivative_reports_a_kink():
    """z = 0 with the row z_0 <= 0 tight at a zero multiplier: a cost pushing z_0 up meets
    the row at once, so the fixed-set derivative (dz_0 = 1) is not the QP's (0 that way)."""
    qp = DenseQP(np.eye(2), np.array([[1.0, 0.0]]))
    f, b = np.zeros(2), np.zeros(1)
    sol = qp.solve(f, b)
    assert sol.ok
    dz = np.zeros((2, 2))
    df = np.array([[-1.0, 0.0], [0.0, 1.0]])  # along z_0 (into the row), along z_1 (not)
    db = np.zeros((1, 2))
    assert not solution_derivative(qp.data, b, df, db, np.full(2, 1e-6), dz)
    # the second direction alone never moves the row: no kink along it
    assert solution_derivative(qp.data, b, df[:, 1:], db[:, 1:], np.full(1, 1e-6), dz[:, 1:])
    np.testing.assert_allclose(dz[:, 1], [0.0, -1.0])
    # away from the row by more than the step: the slope is the QP's again
    b_far = np.array([1e-3])
    qp.solve(f, b_far)
    assert solution_derivative(qp.data, b_far, df, db, np.full(2, 1e-6), dz)


@pytest.mark.parametrize("seed", range(4))
def test_the_empty_set_tables_give_the_general_derivative_and_verdict(seed):
    """With no row active, the precomputed tables (qp.free_derivative) give the same
    derivative and the same kink verdict as solution_derivative: far from every row, and
    with one row's slack within the step (a kink)."""
    rng = np.random.default_rng(seed)
    h, a, _, _ = _random_qp(rng)
    qp = DenseQP(h, a)
    df, db = rng.normal(size=(6, 3)), rng.normal(size=(20, 3))
    free_dz, rates = np.zeros((6, 3)), np.zeros((20, 3))
    free_derivative(qp.data, df, db, free_dz, rates)
    f = 0.1 * rng.normal(size=6)
    z0 = -np.linalg.solve(h, f)
    for gap in (1.0, 1e-9):
        b = a @ z0 + 1.0  # every row slack by 1 at the unconstrained optimum
        b[3] = a[3] @ z0 + gap  # row 3 slack by ``gap``
        sol = qp.solve(f, b)
        assert sol.ok and not sol.active.any()
        dz = np.zeros((6, 3))
        general = solution_derivative(qp.data, b, df, db, np.full(3, 1e-6), dz)
        assert general == (gap > 1e-3)
        assert free_set_holds(qp.data, b, rates, np.full(3, 1e-6)) == general
        np.testing.assert_array_equal(free_dz, dz)
    # a solve with a row active is not the table's
    b = rng.uniform(0.1, 1.0, size=20)
    sol = qp.solve(3.0 * rng.normal(size=6), b)
    assert sol.ok and sol.active.any()
    assert not free_set_holds(qp.data, b, rates, np.full(3, 1e-6))


def _move(data, inputs):
    err, rate, dhat, lo, hi = inputs
    return solve_axis_mpc(data, err, rate, np.full(data.ff_acc.shape[0], 0.3), dhat, lo, hi)


@pytest.mark.parametrize(("err", "active"), [(0.01, False), (0.4, True), (-3.5, True)])
def test_axis_mpc_gradient_equals_resolving(err, active):
    """The move's derivative in (error, rate, d̂, both input bounds), from the active set,
    against re-solving: unconstrained, at an input bound and at the soft output bound."""
    data = build_axis_mpc(MPCSettings(period=0.01, q_rate=0.01, r=1e-4, error_bound=1.0), 0.01)
    x = np.array([err, 0.2 * err, 0.05, -4.0, 4.0])
    move, status = _move(data, x)
    assert status == 1
    assert (data.qp.info[1] > 0) == active
    grad = np.zeros(5)
    assert axis_mpc_gradient(data, np.full(5, 1e-6), grad)
    fd = np.zeros(5)
    for c in range(5):
        h = 1e-7 * max(1.0, abs(x[c]))
        up, down = x.copy(), x.copy()
        up[c] += h
        down[c] -= h
        fd[c] = (_move(data, up)[0] - _move(data, down)[0]) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-6 * max(1.0, np.abs(fd).max()))
    assert np.abs(grad).max() > 0.0


def _flown(position_limits=None, vertical_gain=0.02):
    p = QuadrotorParams.paper()
    ref = Circle()
    gains = (0.02, 0.02, vertical_gain, 0.0, 0.0, 0.0)
    sc = Scenario(p, ref, PaperDisturbance(gains=gains), TimeGrid(3.0, 0.01, 10))
    ctl = make_controller("mpc-ilc", ref, p, duration=3.0)
    assert isinstance(ctl, LearningController)
    if position_limits is not None:
        fb = ctl.feedback
        fb.bundle = fb.bundle._replace(position_limits=np.asarray(position_limits, float))
    run_trial(sc, ctl)
    assert ctl.last_record is not None
    return ctl, ctl.last_record


@numba.njit
def _step(bundle, k, x, cs, ff, u):  # type: ignore[no-untyped-def]
    return controller_step(bundle, k, x, cs, ff, u)


def _vertical_bound_active(ctl, rec):
    """Samples whose vertical MPC (the position loop's last solve) ends with a row active."""
    bundle = ctl.feedback.bundle
    cs = np.empty(rec.controller_states.shape[1])
    u = np.empty(4)
    count = 0
    for k in range(rec.steps):
        cs[:] = rec.controller_states[k]
        _step(bundle, k, rec.states[k], cs, rec.feedforward[k].copy(), u)
        count += int(bundle.position.mpc.qp.info[1] > 0)
    return count


@pytest.mark.parametrize(("limits", "vertical_gain"),
                         [(None, 0.02), ([[-6.0, 6.0], [-6.0, 6.0], [-1.5, 1.5]], 0.1)])
def test_exact_period_jacobian_equals_finite_differences(monkeypatch, limits, vertical_gain):
    """The lifted model from the QPs' active sets equals the one from finite differences of
    the whole controller step (re-solving every QP); in the second case a vertical push and
    tight vertical bounds keep the vertical MPC's input bound active in part of the trial."""
    ctl, rec = _flown(limits, vertical_gain)
    if limits is not None:
        active = _vertical_bound_active(ctl, rec)
        assert 0 < active < rec.steps, active
    exact = ctl.linearize(rec)
    monkeypatch.setattr(lifted, "CARRIED_STATE", np.array([-1]))  # differenced whole
    whole = ctl.linearize(rec)
    assert whole is not exact  # another layout: not the kept model
    np.testing.assert_allclose(exact.a, whole.a, rtol=0, atol=1e-5 * np.abs(whole.a).max())
    np.testing.assert_allclose(exact.b, whole.b, rtol=0, atol=1e-5 * np.abs(whole.b).max())


def test_a_non_finite_sample_is_differenced_and_the_others_keep_their_blocks():
    """The blocks' kernel stops at a sample whose state is not finite, the whole step's
    finite differences take it, and the blocks go on after it: the samples before it are
    the clean trajectory's bit for bit, those after it close to them."""
    ctl, rec = _flown()
    fb, j = ctl.feedback, rec.steps // 2
    clean = lifted.linearize_closed_loop(fb, rec.states, rec.controller_states,
                                         rec.feedforward, reuse=False)
    states = rec.states.copy()
    states[j, 9] = np.nan  # a body rate the sensor lost
    mixed = lifted.linearize_closed_loop(fb, states, rec.controller_states, rec.feedforward,
                                         reuse=False)
    assert np.array_equal(mixed.a[:j], clean.a[:j]) and np.array_equal(mixed.b[:j], clean.b[:j])
    assert np.isnan(mixed.a[j, :12]).all()  # differenced about a NaN: the sample says so
    assert np.isfinite(mixed.a[j + 1:]).all() and np.isfinite(mixed.b[j + 1:]).all()
    scale = np.abs(clean.a).max()
    np.testing.assert_allclose(mixed.a[j + 1:], clean.a[j + 1:], rtol=0, atol=1e-6 * scale)


def test_frozen_and_writable_trajectories_share_one_compiled_linearization():
    """A rehearsal's trajectory is read-only, a trial's writable: numba would compile the
    whole linearization once for each (a minute of a cold run), so both are passed read-only
    and the second reuses the first's kernel, with the same result."""
    ctl, rec = _flown()
    fb = ctl.feedback
    writable = lifted.linearize_closed_loop(fb, rec.states, rec.controller_states,
                                            rec.feedforward, reuse=False)
    compiled = len(lifted._linearize_blocks.signatures)
    frozen = [np.array(a) for a in (rec.states, rec.controller_states, rec.feedforward)]
    for a in frozen:
        a.flags.writeable = False
    again = lifted.linearize_closed_loop(fb, *frozen, reuse=False)
    assert len(lifted._linearize_blocks.signatures) == compiled
    assert np.array_equal(again.a, writable.a) and np.array_equal(again.b, writable.b)


def _axis_inputs(rec, k, axis):
    """An axis command's inputs at sample ``k`` of ``rec`` (as lifted._cascade_jacobian
    builds them): measured pair, (commanded angle,) the three carried slots."""
    base, ax, att = axis
    x, cs = rec.states[k], rec.controller_states[k]
    if att:
        return np.array([x[3 + ax], x[9 + ax], 0.01 * np.sin(k), *cs[base:base + 3], 0.0])
    return np.array([x[ax], x[6 + ax], *cs[base:base + 3], 0.0, 0.0])


@pytest.mark.parametrize("bounded", [False, True])
def test_exact_mpc_axis_blocks_equal_differencing_the_axis(bounded):
    """An MPC axis's exact partials (the QP's active set, the estimate and the guards) equal
    finite differences of the axis command with a re-solve per input (lifted._axis_blocks),
    every axis of both loops along a flown trial; ``bounded`` puts the disturbance estimate
    beyond its bound (the estimate's clip: it then holds, in every input)."""
    from quadilc.control.cascade import AXIS_SLOTS, CS_ATT, CS_POS

    ctl, rec = _flown()
    c = ctl.feedback.bundle
    cs = np.empty(rec.controller_states.shape[1])
    worst = 0.0
    for k in range(5, rec.steps, 23):
        cs0 = rec.controller_states[k].copy()
        for att, law in ((False, c.position), (True, c.attitude)):
            for ax in range(3):
                base = (CS_ATT if att else CS_POS) + AXIS_SLOTS * ax
                axis = (base, ax, att)
                inp = _axis_inputs(rec, k, axis)
                lim = c.attitude_limits[ax] if att else c.position_limits[ax]
                if bounded:  # d̂ beyond half the command range: clipped by the estimate
                    inp[3 if att else 2] = 0.6 * max(abs(lim[0]), abs(lim[1]))
                out = []
                for fn in (lifted._mpc_axis_blocks, lifted._axis_blocks):
                    work = np.zeros((16, 7))
                    work[0, :2] = lim
                    cmd, d_cmd = np.zeros(5), np.zeros((5, 7))
                    ok = fn(law, c, cs, cs0, axis, k, inp, True, (cmd, d_cmd, work))
                    assert ok is None or ok
                    out.append(d_cmd)
                scale = max(1.0, np.abs(out[1]).max())
                np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-5 * scale)
                worst = max(worst, np.abs(out[0][1]).max())
    assert (worst == 0.0) if bounded else (worst > 0.0)


def test_exact_mpc_prediction_equals_differencing_it():
    """The MPC prediction's exact partials equal finite differences of the prediction."""
    ctl, rec = _flown()
    c = ctl.feedback.bundle
    cs = np.zeros(rec.controller_states.shape[1])
    rng = np.random.default_rng(3)
    for law in (c.position, c.attitude):
        for _ in range(5):
            pred_in = rng.normal(size=7)
            exact, fd = np.zeros((3, 7)), np.zeros((3, 7))
            lifted._mpc_predict_blocks(law.mpc, exact)
            lifted._predict_blocks(law, cs, 1, pred_in, fd, np.zeros((3, 7)))
            np.testing.assert_allclose(exact, fd, rtol=0, atol=1e-7)
            assert exact[1, 6] > 0.0
