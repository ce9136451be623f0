"""The norm-optimal step on a lifted model is the least-squares solution of its own cost."""

import numpy as np
import pytest

from quadilc.learning.lifted import LTVModel, norm_optimal_step


def _small_ltv(rng, steps=8, n=5, inputs=2):
    a = 0.6 * rng.normal(size=(steps, n, n)) / np.sqrt(n)
    b = rng.normal(size=(steps, n, inputs))
    return LTVModel(a, b)


def _lifted_matrix(model, inputs):
    """Δy at instants 1..N (3 N) against Δf (N F), one unit change at a time."""
    n = model.steps
    cols = []
    for k in range(n):
        for f in range(inputs):
            d = np.zeros((n, inputs))
            d[k, f] = 1.0
            cols.append(model.apply(d)[1:].reshape(-1))
    return np.array(cols).T


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("reg,smooth", [(1e-3, 1e-3), (0.1, 0.5), (1.0, 1e-6)])
def test_norm_optimal_step_equals_batch_least_squares(seed, reg, smooth):
    rng = np.random.default_rng(seed)
    model = _small_ltv(rng)
    n, f = model.steps, model.b.shape[2]
    err = rng.normal(size=(n + 1, 3))
    p = _lifted_matrix(model, f)
    # Σ_k ‖e_k − Δy_k‖² + reg ‖Δ_k‖² + smooth ‖Δ_k − Δ_{k−1}‖², Δ_{−1} = 0
    diff = np.eye(n * f) - np.eye(n * f, k=-f)
    h = p.T @ p + reg * np.eye(n * f) + smooth * diff.T @ diff
    expected = np.linalg.solve(h, p.T @ err[1:].reshape(-1)).reshape(n, f)
    got = norm_optimal_step(model, err, reg, smooth)
    assert np.allclose(got, expected, rtol=1e-7, atol=1e-9), np.abs(got - expected).max()


def test_norm_optimal_step_refuses_an_error_of_the_wrong_length():
    model = _small_ltv(np.random.default_rng(0))
    with pytest.raises(ValueError, match="error"):
        norm_optimal_step(model, np.zeros((model.steps, 3)))


def test_a_factored_solver_gives_every_error_its_own_optimum():
    """The Riccati gains do not depend on the error: one factorization, then each error's
    step is its own batch least-squares solution (what a caller keeping a model relies on)."""
    from quadilc.learning.lifted import NormOptimalSolver

    rng = np.random.default_rng(3)
    model = _small_ltv(rng)
    n, f = model.steps, model.b.shape[2]
    reg, smooth = 1e-2, 1e-1
    p = _lifted_matrix(model, f)
    diff = np.eye(n * f) - np.eye(n * f, k=-f)
    h = p.T @ p + reg * np.eye(n * f) + smooth * diff.T @ diff
    solver = NormOptimalSolver.factor(model, reg, smooth)
    for _ in range(3):
        err = rng.normal(size=(n + 1, 3))
        expected = np.linalg.solve(h, p.T @ err[1:].reshape(-1)).reshape(n, f)
        got = solver.step(err)
        assert np.allclose(got, expected, rtol=1e-7, atol=1e-9), np.abs(got - expected).max()
    with pytest.raises(ValueError, match="error"):
        solver.step(np.zeros((n, 3)))
