"""Jet (truncated Taylor) arithmetic against known series."""

import math

import numpy as np
import pytest

from quadilc.references.jets import Jet, cos, sin, sincos

T = np.array([-1.3, 0.0, 0.4, 2.7])


def test_variable_and_constant_derivatives():
    t = Jet.variable(T)
    np.testing.assert_array_equal(t.derivatives(), [T, np.ones(4), *np.zeros((3, 4))])
    c = Jet.constant(2.5)
    np.testing.assert_array_equal(c.derivatives(), [2.5, 0, 0, 0, 0])
    assert t.order == 4 and t.shape == (4,)


def test_sin_cos_cycle_derivatives():
    t = Jet.variable(T)
    expected_sin = [np.sin(T), np.cos(T), -np.sin(T), -np.cos(T), np.sin(T)]
    expected_cos = [np.cos(T), -np.sin(T), -np.cos(T), np.sin(T), np.cos(T)]
    np.testing.assert_allclose(sin(t).derivatives(), expected_sin, rtol=0, atol=1e-14)
    np.testing.assert_allclose(cos(t).derivatives(), expected_cos, rtol=0, atol=1e-14)


def test_sin_of_scaled_and_shifted_argument_chain_rule():
    w, phi = 3.0, 0.7
    s, c = sincos(w * Jet.variable(T) + phi)
    u = w * T + phi
    for k in range(5):
        # d^k/dt^k sin(w t + phi) = w^k sin(u + k pi / 2)
        np.testing.assert_allclose(s.derivatives()[k], w**k * np.sin(u + k * np.pi / 2), atol=1e-12)
        np.testing.assert_allclose(c.derivatives()[k], w**k * np.cos(u + k * np.pi / 2), atol=1e-12)


def test_sin_of_nonlinear_argument():
    # sin(t^2) at t = 0 has series t^2 - t^6/6: only the h^2 coefficient survives to order 4,
    # a test of the multi-term recurrence (j u_j with u_2 != 0).
    t = Jet.variable(0.0)
    np.testing.assert_allclose(sin(t * t).coeffs, [0, 0, 1, 0, 0], atol=1e-15)
    # cos(t^2) = 1 - t^4 / 2
    np.testing.assert_allclose(cos(t * t).coeffs, [1, 0, 0, 0, -0.5], atol=1e-15)


def test_geometric_series_division():
    # 1 / (1 - h) = 1 + h + h^2 + ...
    q = 1.0 / (1.0 - Jet.variable(0.0))
    np.testing.assert_allclose(q.coeffs, np.ones(5), rtol=0, atol=1e-15)
    # d^k/dt^k 1/t = (-1)^k k! / t^(k+1)
    t0 = np.array([0.5, 2.0, -3.0])
    d = (1.0 / Jet.variable(t0)).derivatives()
    for k in range(5):
        np.testing.assert_allclose(d[k], (-1) ** k * math.factorial(k) / t0 ** (k + 1), rtol=1e-13)


def test_division_inverts_multiplication_and_tan_series():
    t = Jet.variable(T)
    a = sin(t) + 2.0
    b = cos(t) * t + 3.0
    np.testing.assert_allclose((a * b / b).coeffs, a.coeffs, rtol=1e-12, atol=1e-12)
    # tan t at 0 = t + t^3/3 + ...
    tan = sin(Jet.variable(0.0)) / cos(Jet.variable(0.0))
    np.testing.assert_allclose(tan.coeffs, [0, 1, 0, 1 / 3, 0], atol=1e-15)


def test_polynomial_products_and_power():
    t = Jet.variable(2.0)
    p = (t + 1.0) ** 3  # (t+1)^3: derivatives 27, 27, 18, 6, 0 at t = 2
    np.testing.assert_allclose(p.derivatives(), [27, 27, 18, 6, 0], rtol=1e-15)
    np.testing.assert_allclose((t**5).derivatives(), [32, 80, 160, 240, 240], rtol=1e-15)
    np.testing.assert_allclose((t**0).coeffs, [1, 0, 0, 0, 0])
    q = 3.0 - 2.0 * t  # reflected operators
    np.testing.assert_allclose(q.coeffs, [-1, -2, 0, 0, 0])
    with pytest.raises(ValueError, match="^exponent:"):
        _ = t**-1


def test_broadcasting_scalar_jet_with_array_jet_and_ndarray_operand():
    scalar = Jet.variable(1.0)  # coeffs shape (5,)
    arr = Jet.variable(np.array([0.0, 1.0, 2.0]))  # coeffs shape (5, 3)
    prod = scalar * arr
    assert prod.shape == (3,)
    # (t * s) with t = 1 + h and s = tk + h: value tk, first coefficient 1 + tk, second 1
    np.testing.assert_allclose(prod.coeffs[:3], [[0, 1, 2], [1, 2, 3], [1, 1, 1]])
    shifted = np.array([10.0, 20.0, 30.0]) + scalar  # ndarray on the left defers to Jet
    assert isinstance(shifted, Jet)
    np.testing.assert_allclose(shifted.coeffs[:2], [[11, 21, 31], [1, 1, 1]])


def test_derivative_method_and_order_mismatch():
    s = sin(Jet.variable(T))
    d = s.derivative()
    assert d.order == 3
    np.testing.assert_allclose(d.derivatives(), cos(Jet.variable(T, order=3)).derivatives())
    with pytest.raises(ValueError, match="^order:"):
        _ = Jet.variable(0.0, order=3) + Jet.variable(0.0, order=4)
