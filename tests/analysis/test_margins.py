"""The margin computation on loops whose margins are known in closed form.

A discrete integrator with an n-period delay, ``L(z) = kT z^{-n} / (z − 1)``, has on the unit
circle ``|L| = kT / (2 sin(ωT/2))`` and ``∠L = −π/2 − ωT (n + 1/2)``, so

- gain crossover ``ω_c = (2/T) asin(kT/2)``, phase margin ``π/2 − ω_c T (n + 1/2)``;
- phase crossover ``ω_180 = π / (T (2n + 1))``, gain margin ``2 sin(ω_180 T/2) / (kT)``;
- delay margin ``PM / ω_c``;
- without delay, ``|S − T| = |z − 1 − kT| / |z − 1 + kT|`` peaks at z = −1, so the disk
  margin is ``α = 2 (2 − kT) / (2 + kT)`` and ``|S|`` peaks at ``2 / (2 − kT)``.

The definitions themselves are checked by what they promise: the loop scaled by its gain
margin, or delayed by its delay margin, is on the edge of instability (closed-loop
eigenvalues).
"""

import math

import numpy as np
import pytest

from quadilc.analysis.loops import StateSpace, frequency_grid, loop_margins

T = 0.01


def delayed_integrator(k: float, n: int) -> StateSpace:
    """x⁺ = x + kT d_n, d_1⁺ = v, d_{i+1}⁺ = d_i; y = x: y/v = kT z^{-n} / (z − 1)."""
    size = n + 1
    a = np.zeros((size, size))
    b = np.zeros((size, 1))
    a[0, 0] = 1.0
    if n == 0:
        b[0, 0] = k * T
    else:
        a[0, n] = k * T
        b[1, 0] = 1.0
        for i in range(2, n + 1):
            a[i, i - 1] = 1.0
    c = np.zeros((1, size))
    c[0, 0] = 1.0
    return StateSpace(a, b, c, np.zeros((1, 1)), T)


def closed_loop_radius(loop: StateSpace, gain: float = 1.0, delay: int = 0) -> float:
    """Spectral radius of v = −gain · z^{-delay} · L v (the loop closed, negative feedback)."""
    n = loop.states
    size = n + delay
    a = np.zeros((size, size))
    a[:n, :n] = loop.a
    if delay == 0:
        a[:n, :n] -= gain * loop.b @ loop.c
    else:
        # a chain of delay states carries −gain·y to the loop's input
        a[n, :n] = -gain * loop.c[0]
        for i in range(1, delay):
            a[n + i, n + i - 1] = 1.0
        a[:n, size - 1] = loop.b[:, 0]
    return float(np.max(np.abs(np.linalg.eigvals(a))))


@pytest.mark.parametrize("k,n", [(5.0, 3), (2.0, 0), (20.0, 1), (0.5, 10)])
def test_delayed_integrator_margins_are_the_analytic_ones(k, n):
    m = loop_margins(delayed_integrator(k, n))
    wc = 2.0 / T * math.asin(k * T / 2.0)
    pm = math.pi / 2 - wc * T * (n + 0.5)
    w180 = math.pi / (T * (2 * n + 1))
    gm = 2.0 * math.sin(w180 * T / 2) / (k * T)
    assert m.crossovers == pytest.approx((wc,), rel=1e-9)
    assert m.crossover == pytest.approx(wc, rel=1e-9)
    assert m.phase_margin == pytest.approx(math.degrees(pm), abs=1e-7)
    assert m.delay_margin == pytest.approx(pm / wc, rel=1e-8)
    assert m.delay_margin_periods == pytest.approx(pm / wc / T, rel=1e-8)
    assert m.phase_crossover == pytest.approx(w180, rel=1e-9)
    assert m.gain_margin == pytest.approx(20 * math.log10(gm), abs=1e-7)
    assert m.gain_margin_low is None  # the phase never passes −180° where |L| > 1


@pytest.mark.parametrize("k", [2.0, 20.0, 100.0])
def test_undelayed_integrator_disk_margin_is_the_analytic_one(k):
    m = loop_margins(delayed_integrator(k, 0))
    a = k * T
    alpha = 2 * (2 - a) / (2 + a)
    assert m.disk_margin == pytest.approx(alpha, rel=1e-9)
    assert m.disk_phase_margin == pytest.approx(math.degrees(2 * math.atan(alpha / 2)),
                                                rel=1e-9)
    low, high = m.disk_gain_margin
    assert high == pytest.approx(20 * math.log10((2 + alpha) / (2 - alpha)), rel=1e-9)
    assert low == pytest.approx(-high, rel=1e-9)
    assert m.sensitivity_peak == pytest.approx(20 * math.log10(2 / (2 - a)), rel=1e-9)
    # phase crossover at the Nyquist frequency itself (L is real and negative there)
    assert m.phase_crossover == pytest.approx(math.pi / T)


@pytest.mark.parametrize("k,n", [(5.0, 3), (20.0, 1), (0.5, 10)])
def test_gain_and_delay_margins_put_the_loop_on_the_edge(k, n):
    loop = delayed_integrator(k, n)
    m = loop_margins(loop)
    assert closed_loop_radius(loop) < 1.0
    g = 10 ** (m.gain_margin / 20)
    assert closed_loop_radius(loop, g * (1 - 1e-6)) < 1.0
    assert closed_loop_radius(loop, g * (1 + 1e-6)) > 1.0
    # whole periods of extra delay: stable below the delay margin, unstable above it
    d = m.delay_margin_periods
    assert abs(d - round(d)) > 1e-3  # not on the boundary itself
    assert closed_loop_radius(loop, 1.0, math.floor(d)) < 1.0
    assert closed_loop_radius(loop, 1.0, math.ceil(d)) > 1.0


def test_a_loop_without_crossover_has_no_phase_or_delay_margin():
    m = loop_margins(delayed_integrator(5.0, 0).select([0], np.array([[1e-6]])),
                     frequency_grid(T, lowest=1.0))
    assert m.crossovers == () and m.phase_margin is None and m.delay_margin is None


def test_margins_refuse_a_mimo_model():
    mimo = StateSpace(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), T)
    with pytest.raises(ValueError, match="loop: expected a SISO model"):
        loop_margins(mimo)
