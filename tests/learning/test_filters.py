"""The Q-filter's own Butterworth design and forward-backward pass against scipy.signal's."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from quadilc.learning.filters import QFilter, _butter, lead


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("cutoff", [0.01, 0.05, 0.3, 0.9])
def test_the_design_is_scipy_s_butterworth(order, cutoff):
    b, a = butter(order, cutoff)
    mine_b, mine_a = _butter(order, cutoff)
    np.testing.assert_allclose(mine_b, b, rtol=1e-12, atol=0)
    np.testing.assert_allclose(mine_a, a, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("cutoff_hz", [0.5, 3.0, 20.0])
@pytest.mark.parametrize("shape", [(2000, 3), (400,), (25, 2), (300, 2, 3)])
def test_the_forward_backward_pass_is_scipy_s_filtfilt(order, cutoff_hz, shape):
    """Random walks (a drift the odd extension must carry through the ends), a vector,
    channels and a block of them, down to a signal just longer than the padding."""
    dt = 0.01
    x = np.random.default_rng(order).standard_normal(shape).cumsum(axis=0)
    b, a = butter(order, cutoff_hz / (0.5 / dt))
    want = filtfilt(b, a, x, axis=0)
    got = QFilter(cutoff_hz, order).apply(x, dt)
    assert got.shape == x.shape
    # the transfer-function form loses digits as the order rises and the cutoff falls
    # (both implementations alike); the Q-filters here are of order 2
    tol = 1e-12 if order <= 2 else 1e-9
    np.testing.assert_allclose(got, want, rtol=0, atol=tol * np.abs(want).max())


def test_what_the_filter_cannot_shape_is_returned_unchanged_as_a_copy():
    x = np.arange(9.0)  # no longer than the order-2 filter's padding, 3 · 3 samples
    for q, dt in ((QFilter(60.0), 0.01), (QFilter(1.0), 0.01)):  # above Nyquist; too short
        y = q.apply(x, dt)
        np.testing.assert_array_equal(y, x)
        assert y is not x


def test_a_constant_passes_unchanged_and_the_gain_at_the_cutoff_is_a_quarter():
    """filtfilt squares the magnitude: |H|² at the cutoff is 1/2 · 1/2."""
    dt, cutoff, n = 0.01, 2.0, 4000
    q = QFilter(cutoff, 2)
    np.testing.assert_allclose(q.apply(np.full(n, 3.0), dt), 3.0, rtol=1e-12)
    t = np.arange(n) * dt
    y = q.apply(np.sin(2 * np.pi * cutoff * t), dt)
    middle = slice(n // 4, 3 * n // 4)
    assert np.max(np.abs(y[middle])) == pytest.approx(0.5, abs=0.01)


def test_learning_does_not_import_scipy_signal_or_stats():
    """Each costs a learning process 0.5-0.9 s (docs/architecture.md)."""
    code = ("import sys\n"
            "from quadilc.learning.filters import QFilter\n"
            "from quadilc.learning.identification import drift_trend\n"
            "import numpy as np\n"
            "QFilter(1.0).apply(np.ones((100, 2)), 0.01)\n"
            "drift_trend([(0, 1.0), (1, 1.1), (2, 1.2), (3, 1.3)], 1e-3)\n"
            "print(sorted(m for m in ('scipy.signal', 'scipy.stats') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_lead_shifts_earlier_and_holds_the_last_value():
    x = np.arange(5.0)
    np.testing.assert_array_equal(lead(x, 2), [2.0, 3.0, 4.0, 4.0, 4.0])
    np.testing.assert_array_equal(lead(x, 0), x)
