"""Truncated Taylor-series ("jet") arithmetic for exact time derivatives.

A jet of order ``K`` at a point ``t0`` stores the Taylor coefficients of a function
``f(t0 + h) = c_0 + c_1 h + ... + c_K h^K + O(h^(K+1))``. Arithmetic on jets propagates the
coefficients exactly (up to floating-point rounding), so evaluating a formula on the jet
``t0 + h`` (:meth:`Jet.variable`) yields all time derivatives ``f^(k)(t0) = k! * c_k`` without
symbolic differentiation or finite differences.

Coefficients are held in an array of shape ``(K + 1, *shape)``: axis 0 is the Taylor order and
the remaining axes are the (broadcastable) value shape, so one jet can carry many evaluation
times at once.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["DEFAULT_ORDER", "Jet", "cos", "sin", "sincos"]

FloatArray = npt.NDArray[np.float64]

#: Order needed for differential flatness of a quadrotor: position up to snap.
DEFAULT_ORDER = 4


class Jet:
    """Truncated Taylor series ``sum_k coeffs[k] * h**k`` (``k = 0..order``).

    Supports ``+``, ``-``, ``*``, ``/`` and non-negative integer ``**`` with other jets of the
    same order and with constants (floats or arrays broadcastable to the value shape), plus
    :func:`sin`, :func:`cos` and :func:`sincos`. Division by a jet whose value is zero gives
    ``inf``/``nan`` exactly as NumPy does.
    """

    __slots__ = ("coeffs",)
    # Make ``ndarray <op> Jet`` defer to Jet's reflected operators instead of building an
    # object array element by element.
    __array_ufunc__ = None

    coeffs: FloatArray

    def __init__(self, coeffs: npt.ArrayLike) -> None:
        c = np.asarray(coeffs, dtype=np.float64)
        if c.ndim == 0:
            raise ValueError("coeffs: must have at least one axis (the Taylor order)")
        self.coeffs = c

    # ------------------------------------------------------------------ construction
    @classmethod
    def variable(cls, t: npt.ArrayLike, order: int = DEFAULT_ORDER) -> Jet:
        """Jet of the independent variable ``t + h`` (value ``t``, unit first coefficient)."""
        _check_order(order)
        t_arr = np.asarray(t, dtype=np.float64)
        c = np.zeros((order + 1, *t_arr.shape))
        c[0] = t_arr
        if order >= 1:
            c[1] = 1.0
        return cls(c)

    @classmethod
    def constant(cls, value: npt.ArrayLike, order: int = DEFAULT_ORDER) -> Jet:
        """Jet of a constant (all derivatives zero)."""
        _check_order(order)
        v = np.asarray(value, dtype=np.float64)
        c = np.zeros((order + 1, *v.shape))
        c[0] = v
        return cls(c)

    # ------------------------------------------------------------------ inspection
    @property
    def order(self) -> int:
        """Highest Taylor order ``K`` carried."""
        return int(self.coeffs.shape[0]) - 1

    @property
    def shape(self) -> tuple[int, ...]:
        """Value shape (coefficient array shape without the order axis)."""
        return tuple(self.coeffs.shape[1:])

    @property
    def value(self) -> FloatArray:
        """``f(t0)``, shape :attr:`shape`."""
        return self.coeffs[0]

    def derivatives(self) -> FloatArray:
        """``f^(k)(t0) = k! * c_k`` for ``k = 0..order``, shape ``(order + 1, *shape)``."""
        fact = np.array([math.factorial(k) for k in range(self.order + 1)], dtype=np.float64)
        return self.coeffs * fact.reshape((-1,) + (1,) * (self.coeffs.ndim - 1))

    def derivative(self) -> Jet:
        """Jet of ``f'`` (one order lower, since the top coefficient is lost)."""
        if self.order == 0:
            raise ValueError("order: cannot differentiate a jet of order 0")
        k = np.arange(1, self.order + 1, dtype=np.float64)
        return Jet(self.coeffs[1:] * k.reshape((-1,) + (1,) * (self.coeffs.ndim - 1)))

    def __repr__(self) -> str:
        return f"Jet(order={self.order}, shape={self.shape}, coeffs={self.coeffs.tolist()!r})"

    # ------------------------------------------------------------------ arithmetic
    def _lift(self, other: object) -> Jet:
        if isinstance(other, Jet):
            if other.order != self.order:
                raise ValueError(
                    f"order: cannot combine jets of order {self.order} and {other.order}"
                )
            return other
        try:
            return Jet.constant(np.asarray(other, dtype=np.float64), self.order)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"cannot combine Jet with {type(other).__name__}") from exc

    def __neg__(self) -> Jet:
        return Jet(-self.coeffs)

    def __pos__(self) -> Jet:
        return self

    def __add__(self, other: object) -> Jet:
        a, b = _aligned(self, self._lift(other))
        return Jet(a + b)

    def __radd__(self, other: object) -> Jet:
        return self.__add__(other)

    def __sub__(self, other: object) -> Jet:
        a, b = _aligned(self, self._lift(other))
        return Jet(a - b)

    def __rsub__(self, other: object) -> Jet:
        a, b = _aligned(self._lift(other), self)
        return Jet(a - b)

    def __mul__(self, other: object) -> Jet:
        if not isinstance(other, Jet):
            # Scaling by a constant needs no convolution.
            a, b = _aligned(self, self._lift(other))
            return Jet(a * b[:1])
        a, b = _aligned(self, self._lift(other))
        return Jet(_mul(a, b))

    def __rmul__(self, other: object) -> Jet:
        return self.__mul__(other)

    def __truediv__(self, other: object) -> Jet:
        a, b = _aligned(self, self._lift(other))
        return Jet(_div(a, b))

    def __rtruediv__(self, other: object) -> Jet:
        a, b = _aligned(self._lift(other), self)
        return Jet(_div(a, b))

    def __pow__(self, n: int) -> Jet:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ValueError(f"exponent: must be a non-negative integer, got {n!r}")
        result = Jet.constant(np.ones(self.shape), self.order)
        base: Jet = self
        k = int(n)
        while k:  # exponentiation by squaring
            if k & 1:
                result = result * base
            k >>= 1
            if k:
                base = base * base
        return result


def _check_order(order: int) -> None:
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0:
        raise ValueError(f"order: must be a non-negative integer, got {order!r}")


def _aligned(a: Jet, b: Jet) -> tuple[FloatArray, FloatArray]:
    """Coefficient arrays of ``a`` and ``b`` reshaped so their value axes broadcast.

    Plain NumPy broadcasting would align the order axis of a scalar jet, shape ``(K+1,)``,
    with the last value axis of the other jet; insert singleton axes after the order axis.
    """
    nd = max(a.coeffs.ndim, b.coeffs.ndim)

    def expand(c: FloatArray) -> FloatArray:
        return c.reshape((c.shape[0],) + (1,) * (nd - c.ndim) + c.shape[1:])

    return expand(a.coeffs), expand(b.coeffs)


def _mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cauchy product truncated at the common order."""
    n = a.shape[0]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for k in range(n):
        acc = a[0] * b[k]
        for i in range(1, k + 1):
            acc = acc + a[i] * b[k - i]
        out[k] = acc
    return out


def _div(a: FloatArray, b: FloatArray) -> FloatArray:
    """Coefficients of ``q = a / b`` from ``a = q * b`` solved order by order."""
    n = a.shape[0]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for k in range(n):
        acc = a[k]
        for i in range(1, k + 1):
            acc = acc - b[i] * out[k - i]
        out[k] = acc / b[0]
    return out


def sincos(x: Jet) -> tuple[Jet, Jet]:
    """``(sin x, cos x)`` computed together, since each one's recurrence needs the other.

    From ``(sin u)' = u' cos u`` and ``(cos u)' = -u' sin u``:
    ``k s_k = sum_{j=1..k} j u_j c_{k-j}`` and ``k c_k = -sum_{j=1..k} j u_j s_{k-j}``.
    """
    u = x.coeffs
    s = np.empty_like(u)
    c = np.empty_like(u)
    s[0] = np.sin(u[0])
    c[0] = np.cos(u[0])
    for k in range(1, u.shape[0]):
        acc_s = np.zeros(u.shape[1:])
        acc_c = np.zeros(u.shape[1:])
        for j in range(1, k + 1):
            acc_s = acc_s + j * u[j] * c[k - j]
            acc_c = acc_c + j * u[j] * s[k - j]
        s[k] = acc_s / k
        c[k] = -acc_c / k
    return Jet(s), Jet(c)


def sin(x: Jet) -> Jet:
    """``sin`` of a jet."""
    return sincos(x)[0]


def cos(x: Jet) -> Jet:
    """``cos`` of a jet."""
    return sincos(x)[1]
