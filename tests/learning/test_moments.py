"""Learning on the moments where the attitude loop's authority limits (issue 14)."""

import numpy as np

from quadilc.learning.moments import authority_windows


def test_authority_windows_mark_the_plateau_of_each_axis_and_widen_it():
    n = 100
    cmd = np.zeros((n, 4))
    cmd[:, 1] = np.sin(np.linspace(0, 3, n))
    cmd[40:50, 1] = 1.2  # a plateau at the limit on roll
    cmd[:, 2] = 0.1 * np.cos(np.linspace(0, 3, n))  # pitch peaks at the first sample
    w = authority_windows(cmd, 0.01, plateau=0.05, margin=0.05)
    assert w.shape == (n, 3)
    assert np.all(w[40:50, 0])
    assert np.all(w[35:55, 0]) and not w[30, 0] and not w[60, 0]
    assert w[0, 1] and not w[50, 1]
    assert not w[:, 2].any()  # an axis that never moves is never marked
