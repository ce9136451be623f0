"""Tests for :mod:`quadilc.control.qp` (exact dense QP solver, numba kernel)."""

from __future__ import annotations

import dataclasses

import numba
import numpy as np
import pytest
from scipy.optimize import nnls

from quadilc.control.qp import (
    QP_INFEASIBLE,
    QP_MAX_ITER,
    QP_NONFINITE,
    QP_SOLVED,
    DenseQP,
    QPData,
    setup_qp,
    solve_qp_kernel,
)

N_U = 5  # input moves
N = N_U + 1  # + slack


def _mpc_like_qp(rng: np.random.Generator, n_soft: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Random MPC-shaped (H, A): rows = [I 0; -I 0] box on the 5 inputs, slack >= 0,
    and ``n_soft`` soft output rows ``g^T u - c s <= h`` (c > 0, so always feasible)."""
    Q = rng.standard_normal((N, N))
    H = Q @ Q.T + 0.1 * np.eye(N)
    H[N_U, N_U] += 10.0  # slack is penalised harder, as in a soft-constrained MPC
    box = np.hstack([np.eye(N_U), np.zeros((N_U, 1))])
    G = rng.standard_normal((n_soft, N))
    G[:, N_U] = -(np.abs(G[:, N_U]) + 0.5)
    A = np.vstack([box, -box, -np.eye(N)[N_U : N_U + 1], G])
    return H, A


def _mpc_like_rhs(rng: np.random.Generator, n_soft: int = 20) -> tuple[np.ndarray, np.ndarray]:
    f = rng.standard_normal(N) * 4.0
    f[N_U] = abs(f[N_U])  # linear slack penalty
    ub = rng.uniform(0.2, 1.5, N_U)
    lb = -rng.uniform(0.2, 1.5, N_U)
    b = np.concatenate([ub, -lb, [0.0], rng.uniform(-0.5, 2.0, n_soft)])
    return f, b


def _scale(H: np.ndarray, f: np.ndarray, b: np.ndarray, z: np.ndarray) -> float:
    return (
        1.0
        + np.max(np.abs(f))
        + np.max(np.abs(b), initial=0.0)
        + np.max(np.abs(H)) * np.max(np.abs(z))
    )


def _assert_kkt(
    H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, z: np.ndarray, lam: np.ndarray
) -> None:
    """KKT conditions of min 1/2 z'Hz + f'z s.t. Az <= b, relative to the problem scale."""
    s = _scale(H, f, b, z)
    r = A @ z - b
    assert np.max(r, initial=0.0) <= 1e-9 * s, "primal infeasible"
    assert np.min(lam, initial=0.0) >= -1e-9 * s, "negative multiplier"
    assert np.max(np.abs(lam * r), initial=0.0) <= 1e-9 * s * s, "complementarity"
    assert np.max(np.abs(H @ z + f + A.T @ lam)) <= 1e-9 * s, "stationarity"


def _assert_optimal_by_certificate(
    H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, z: np.ndarray
) -> int:
    """Independent of the solver's multipliers: z is feasible and some lambda >= 0 on the
    rows active at z gives H z + f + A_act^T lambda = 0 (NNLS residual ~ 0).  For a strictly
    convex QP this proves z is the unique optimum.  Returns the number of active rows."""
    s = _scale(H, f, b, z)
    r = A @ z - b
    assert np.max(r, initial=0.0) <= 1e-9 * s
    act = np.abs(r) <= 1e-9 * s
    grad = H @ z + f
    if not act.any():
        assert np.max(np.abs(grad)) <= 1e-9 * s
        return 0
    _, resid = nnls(A[act].T, -grad)
    assert resid <= 1e-9 * s
    return int(act.sum())


# --------------------------------------------------------------------------------------
# exactness on random MPC-shaped problems
# --------------------------------------------------------------------------------------


def test_random_mpc_problems_satisfy_kkt_exactly() -> None:
    rng = np.random.default_rng(20240601)
    n_active = 0
    n_problems = 300
    for _ in range(n_problems):
        H, A = _mpc_like_qp(rng)
        f, b = _mpc_like_rhs(rng)
        qp = DenseQP(H, A)
        sol = qp.solve(f, b)
        assert sol.status == QP_SOLVED
        _assert_kkt(H, f, A, b, sol.z, sol.lam)
        k = _assert_optimal_by_certificate(H, f, A, b, sol.z)
        # The reported working set is exactly the set of rows with multipliers.
        assert np.all(sol.lam[~sol.active] == 0.0)
        assert np.all(np.abs(A[sol.active] @ sol.z - b[sol.active]) <= 1e-9 * (1 + np.abs(b)).max())
        n_active += k > 0
    # The test is only meaningful if constraints are actually active in many problems.
    assert n_active >= 0.5 * n_problems


def test_matches_tight_daqp_reference() -> None:
    daqp = pytest.importorskip("daqp")
    rng = np.random.default_rng(7)
    n_box_active = 0
    for _ in range(250):
        H, A = _mpc_like_qp(rng)
        f, b = _mpc_like_rhs(rng)
        sol = DenseQP(H, A).solve(f, b)
        x, _, exitflag, _ = daqp.solve(
            H, f, A, b, np.full(b.shape, -1e30), primal_tol=1e-13, dual_tol=1e-14
        )
        assert exitflag == 1
        assert sol.status == QP_SOLVED
        np.testing.assert_allclose(sol.z, x, rtol=0, atol=1e-9 * (1 + np.max(np.abs(x))))
        n_box_active += bool(sol.active[: 2 * N_U].any())
    assert n_box_active >= 50  # box bounds active in many problems


def test_constrained_optimum_is_not_the_clipped_unconstrained_solution() -> None:
    # Coupled H: the unconstrained minimiser is (2, 0); clipping it to the box gives (1, 0),
    # but with z0 = 1 held the optimal z1 is (1.8 - 0.9 * 1) / 1 = 0.9.
    H = np.array([[1.0, 0.9], [0.9, 1.0]])
    A = np.vstack([np.eye(2), -np.eye(2)])
    b = np.ones(4)
    f = -H @ np.array([2.0, 0.0])
    sol = DenseQP(H, A).solve(f, b)
    assert sol.status == QP_SOLVED
    np.testing.assert_allclose(sol.z, [1.0, 0.9], rtol=0, atol=1e-15)
    assert sol.active.tolist() == [True, False, False, False]
    np.testing.assert_allclose(sol.lam, [0.19, 0.0, 0.0, 0.0], rtol=0, atol=1e-15)
    _assert_kkt(H, f, A, b, sol.z, sol.lam)
    z_clip = np.clip(-np.linalg.solve(H, f), -1.0, 1.0)

    def cost(z: np.ndarray) -> float:
        return float(0.5 * z @ H @ z + f @ z)

    assert cost(sol.z) < cost(z_clip) - 0.1


def test_row_scaling_does_not_change_solution() -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        H, A = _mpc_like_qp(rng)
        f, b = _mpc_like_rhs(rng)
        scale = 10.0 ** rng.uniform(-3, 3, A.shape[0])
        s1 = DenseQP(H, A).solve(f, b)
        s2 = DenseQP(H, A * scale[:, None]).solve(f, b * scale)
        assert s1.status == s2.status == QP_SOLVED
        np.testing.assert_allclose(s2.z, s1.z, rtol=0, atol=1e-9 * (1 + np.abs(s1.z).max()))
        np.testing.assert_allclose(s2.lam * scale, s1.lam, rtol=1e-7, atol=1e-9)


def test_degenerate_rows_duplicates_equalities_and_zero_rows() -> None:
    rng = np.random.default_rng(11)
    z_feas = np.zeros(N)
    z_feas[N_U] = 1.0  # u = 0, s = 1 satisfies every row of _mpc_like_qp
    for _ in range(100):
        H, A = _mpc_like_qp(rng)
        f, b = _mpc_like_rhs(rng)
        k = 2 * N_U + 1
        A[k + 1], b[k + 1] = A[k], b[k]  # duplicate row
        A[k + 3], b[k + 3] = 3.0 * A[k + 2], 3.0 * b[k + 2]  # scaled duplicate
        b[k + 4] = A[k + 4] @ z_feas  # equality written as two opposite inequalities
        A[k + 5], b[k + 5] = -A[k + 4], -b[k + 4]
        A[k + 6], b[k + 6] = 0.0, 0.5  # zero row, satisfied
        qp = DenseQP(H, A, warm_start=True)
        for ff in (10.0 * f, 12.0 * f, -10.0 * f):  # second/third solve start warm
            sol = qp.solve(ff, b)
            assert sol.status == QP_SOLVED
            _assert_kkt(H, ff, A, b, sol.z, sol.lam)
            _assert_optimal_by_certificate(H, ff, A, b, sol.z)
            assert abs(A[k + 4] @ sol.z - b[k + 4]) <= 1e-9 * (1 + abs(b[k + 4]))


# --------------------------------------------------------------------------------------
# warm start
# --------------------------------------------------------------------------------------


def test_warm_start_matches_cold_and_saves_iterations() -> None:
    rng = np.random.default_rng(5)
    H, A = _mpc_like_qp(rng)
    cold = DenseQP(H, A)
    warm = DenseQP(H, A, warm_start=True)
    f0, b0 = _mpc_like_rhs(rng)
    it_cold = it_warm = 0
    n_active = 0
    for t in range(400):  # slowly varying data, as in receding-horizon MPC
        f = f0 * (1.0 + 0.8 * np.sin(0.03 * t)) + 0.3 * np.sin(0.05 * t + np.arange(N))
        b = b0 + 0.2 * np.sin(0.02 * t + np.arange(b0.size))
        sc, sw = cold.solve(f, b), warm.solve(f, b)
        assert sc.status == sw.status == QP_SOLVED
        # the same optimal set gives the same bits, whatever the solver's history
        np.testing.assert_array_equal(sw.z, sc.z)
        np.testing.assert_array_equal(sw.lam, sc.lam)
        np.testing.assert_array_equal(sw.active, sc.active)
        _assert_kkt(H, f, A, b, sw.z, sw.lam)
        it_cold += sc.iterations
        it_warm += sw.iterations
        n_active += bool(sc.active.any())
    assert n_active >= 100
    assert it_warm < 0.6 * it_cold


def test_warm_start_recovers_after_failure() -> None:
    H = np.eye(2)
    A = np.vstack([np.eye(2), -np.eye(2)])
    qp = DenseQP(H, A, warm_start=True)
    ok = qp.solve(np.array([-5.0, 0.0]), np.ones(4))
    assert ok.status == QP_SOLVED and ok.active[0]
    bad = qp.solve(np.array([-5.0, 0.0]), np.array([-1.0, 1.0, -1.0, 1.0]))  # z0 <= -1, z0 >= 1
    assert bad.status == QP_INFEASIBLE
    again = qp.solve(np.array([0.0, 5.0]), np.ones(4))
    assert again.status == QP_SOLVED
    np.testing.assert_allclose(again.z, [0.0, -1.0], atol=1e-15)


# --------------------------------------------------------------------------------------
# special cases and failure modes
# --------------------------------------------------------------------------------------


def test_unconstrained_optimum_is_returned_on_fast_path() -> None:
    rng = np.random.default_rng(1)
    H, A = _mpc_like_qp(rng)
    f = rng.standard_normal(N) * 0.01
    b = np.full(A.shape[0], 100.0)
    sol = DenseQP(H, A).solve(f, b)
    assert sol.status == QP_SOLVED
    np.testing.assert_allclose(sol.z, -np.linalg.solve(H, f), rtol=1e-12, atol=1e-15)
    assert sol.iterations == 0
    assert not sol.active.any()
    assert np.all(sol.lam == 0.0)


def test_no_constraints() -> None:
    H = np.array([[4.0, 1.0], [1.0, 3.0]])
    qp = DenseQP(H, np.zeros((0, 2)))
    sol = qp.solve(np.array([1.0, 2.0]), np.zeros(0))
    assert sol.status == QP_SOLVED
    np.testing.assert_allclose(sol.z, -np.linalg.solve(H, [1.0, 2.0]), rtol=1e-14)
    assert sol.active.shape == (0,) and sol.lam.shape == (0,)


@pytest.mark.parametrize("warm", [False, True])
def test_infeasible_problem_is_reported_with_finite_output(warm: bool) -> None:
    # z <= -1 and -z <= -1 (i.e. z >= 1)
    qp = DenseQP(np.array([[2.0]]), np.array([[1.0], [-1.0]]), warm_start=warm)
    sol = qp.solve(np.array([0.3]), np.array([-1.0, -1.0]))
    assert sol.status == QP_INFEASIBLE
    assert not sol.ok
    assert np.all(np.isfinite(sol.z))
    # Larger case: box |z_i| <= 1 plus a row sum(z) >= 10.
    n = 4
    A = np.vstack([np.eye(n), -np.eye(n), -np.ones((1, n))])
    b = np.concatenate([np.ones(2 * n), [-10.0]])
    sol = DenseQP(np.eye(n), A, warm_start=warm).solve(np.zeros(n), b)
    assert sol.status == QP_INFEASIBLE
    assert np.all(np.isfinite(sol.z))
    # A zero row with negative right-hand side (0 <= -1) is infeasible too.
    sol = DenseQP(np.eye(2), np.zeros((1, 2))).solve(np.ones(2), np.array([-1.0]))
    assert sol.status == QP_INFEASIBLE


@pytest.mark.parametrize("where", ["f", "b"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_input_gives_status_and_zeros(where: str, bad: float) -> None:
    rng = np.random.default_rng(2)
    H, A = _mpc_like_qp(rng)
    f, b = _mpc_like_rhs(rng)
    qp = DenseQP(H, A, warm_start=True)
    good = qp.solve(f, b)
    assert good.status == QP_SOLVED
    f_bad, b_bad = f.copy(), b.copy()
    (f_bad if where == "f" else b_bad)[1] = bad
    sol = qp.solve(f_bad, b_bad)
    assert sol.status == QP_NONFINITE
    np.testing.assert_array_equal(sol.z, np.zeros(N))
    assert not sol.active.any()
    # The workspace is not poisoned: the next solve is exact again.
    again = qp.solve(f, b)
    assert again.status == QP_SOLVED
    np.testing.assert_allclose(again.z, good.z, rtol=0, atol=1e-13)


def test_overflow_never_returns_inf() -> None:
    H = np.array([[1.0, 0.9], [0.9, 1.0]])  # -H^{-1} f overflows for |f| ~ 1e308
    qp = DenseQP(H, np.vstack([np.eye(2), -np.eye(2)]))
    sol = qp.solve(np.array([1e308, -1e308]), np.full(4, 1e308))
    assert sol.status == QP_NONFINITE
    np.testing.assert_array_equal(sol.z, [0.0, 0.0])


def test_iteration_limit_is_reported() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        H, A = _mpc_like_qp(rng)
        f, b = _mpc_like_rhs(rng)
        if DenseQP(H, A).solve(f, b).iterations >= 2:
            break
    else:  # pragma: no cover - the generator makes this practically impossible
        pytest.fail("no problem needing two iterations found")
    sol = DenseQP(H, A, max_iter=1).solve(f, b)
    assert sol.status == QP_MAX_ITER
    assert np.all(np.isfinite(sol.z))


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "H",
    [
        np.ones((2, 3)),  # not square
        np.array([[1.0, 0.5], [0.4, 1.0]]),  # not symmetric
        np.array([[1.0, 0.0], [0.0, -1.0]]),  # indefinite
        np.array([[1.0, 2.0], [2.0, 1.0]]),  # indefinite, symmetric
        np.zeros((2, 2)),  # singular
        np.array([[np.nan, 0.0], [0.0, 1.0]]),  # non-finite
        np.array([[1 + 1j, 0.0], [0.0, 1.0]]),  # complex
        np.ones(2),  # 1-D
    ],
)
def test_bad_H_raises_naming_H(H: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"^H: "):
        setup_qp(H, np.eye(2))


def test_tiny_asymmetry_is_accepted() -> None:
    H = np.array([[2.0, 1.0], [1.0 + 1e-15, 2.0]])
    assert isinstance(setup_qp(H, np.eye(2)), QPData)


@pytest.mark.parametrize(
    "A",
    [
        np.ones((3, 3)),  # wrong number of columns
        np.ones((3, 1)),
        np.array([[1.0, np.inf]]),
        np.ones((2, 2, 2)),
        np.array([["a", "b"]]),
    ],
)
def test_bad_A_raises_naming_A(A: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"^A: "):
        setup_qp(np.eye(2), A)


def test_solve_validates_shapes_with_field_names() -> None:
    rng = np.random.default_rng(0)
    H, A = _mpc_like_qp(rng)
    qp = DenseQP(H, A)
    m = A.shape[0]
    with pytest.raises(ValueError, match=r"^f: expected shape \(6,\), got \(5,\)$"):
        qp.solve(np.zeros(5), np.ones(m))
    with pytest.raises(ValueError, match=rf"^b: expected shape \({m},\), got \(3, 1\)$"):
        qp.solve(np.zeros(N), np.ones((3, 1)))


def test_non_contiguous_and_non_float_inputs_are_converted() -> None:
    rng = np.random.default_rng(8)
    H, A = _mpc_like_qp(rng)
    f, b = _mpc_like_rhs(rng)
    qp = DenseQP(H, A)
    ref = qp.solve(f, b)
    f_strided = np.zeros(2 * N)[::2]
    f_strided[:] = f
    b_big = np.zeros((b.size, 2))
    b_big[:, 0] = b
    for ff, bb in [(f_strided, b_big[:, 0]), (list(f), tuple(b)), (f.astype(">f8"), b)]:
        sol = qp.solve(ff, bb)  # type: ignore[arg-type]
        np.testing.assert_array_equal(sol.z, ref.z)
    ints = qp.solve(np.arange(N), np.full(b.size, 2))
    np.testing.assert_array_equal(
        ints.z, qp.solve(np.arange(N, dtype=float), np.full(b.size, 2.0)).z
    )


def test_solution_is_frozen_and_owns_its_arrays() -> None:
    qp = DenseQP(np.eye(2), np.vstack([np.eye(2), -np.eye(2)]))
    s1 = qp.solve(np.array([-5.0, 0.0]), np.ones(4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s1.status = 0  # type: ignore[misc]
    z1, act1, lam1 = s1.z.copy(), s1.active.copy(), s1.lam.copy()
    qp.solve(np.array([0.0, 5.0]), np.ones(4))  # must not overwrite s1's arrays
    np.testing.assert_array_equal(s1.z, z1)
    np.testing.assert_array_equal(s1.active, act1)
    np.testing.assert_array_equal(s1.lam, lam1)
    np.testing.assert_allclose(s1.z, [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(s1.lam, [4.0, 0.0, 0.0, 0.0], atol=1e-14)


# --------------------------------------------------------------------------------------
# numba interoperability
# --------------------------------------------------------------------------------------


# Not cached on purpose: a cached caller keeps the kernel version it was compiled against.
# Plain loops (no slicing/allocation) keep its compile time low.
@numba.njit
def _solve_many(
    data: QPData, F: np.ndarray, B: np.ndarray, f: np.ndarray, b: np.ndarray, Z: np.ndarray
) -> int:
    """Solve problem k with f = F[k], b = B[k] into Z[k]; return the number solved."""
    n_solved = 0
    for k in range(F.shape[0]):
        for i in range(f.shape[0]):
            f[i] = F[k, i]
        for i in range(b.shape[0]):
            b[i] = B[k, i]
        if solve_qp_kernel(data, f, b, Z[k]) == QP_SOLVED:
            n_solved += 1
    return n_solved


@pytest.mark.parametrize("warm", [False, True])
def test_kernel_is_callable_from_njit_code(warm: bool) -> None:
    rng = np.random.default_rng(9)
    H, A = _mpc_like_qp(rng)
    K = 50
    F = np.empty((K, N))
    B = np.empty((K, A.shape[0]))
    for k in range(K):
        F[k], B[k] = _mpc_like_rhs(rng)
    Z = np.full((K, N), np.nan)
    data = setup_qp(H, A, warm_start=warm)
    assert _solve_many(data, F, B, np.empty(N), np.empty(A.shape[0]), Z) == K
    qp = DenseQP(H, A)
    for k in range(K):
        np.testing.assert_allclose(Z[k], qp.solve(F[k], B[k]).z, rtol=0, atol=1e-12)
        _assert_kkt(H, F[k], A, B[k], Z[k], qp.solve(F[k], B[k]).lam)
