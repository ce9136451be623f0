"""What each learning law promises of its update, whatever the errors are."""

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadilc.learning.laws import LawMemory, LearningStep, SignSafeTanhLaw, TrialRecord

N = 12
errors = arrays(float, (N + 1, 3), elements=st.floats(-3, 3, allow_nan=False))


def _record(error, error_rate):
    return TrialRecord(states=np.zeros((N, 12)), controller_states=np.zeros((N, 4)),
                       feedforward=np.zeros((N, 3)), error=error, error_rate=error_rate,
                       control_period=0.01)


def _gains(law, now, before, which):
    """The law's effective gain on ``which`` ("e" or "ed") at each sample, from its update."""
    zeros = np.zeros((N + 1, 3))
    rec = _record(now, zeros) if which == "e" else _record(zeros, now)
    prev = None
    if before is not None:
        prev = _record(before, zeros) if which == "e" else _record(zeros, before)
    step = LearningStep(1, 1.0, prev, LawMemory(), LearningStep.first().linearize)
    out = law.update(np.zeros((N, 3)), rec, step).feedforward
    sig = now[:-1]
    keep = np.abs(sig) > 1e-3
    return out[keep] / sig[keep]


@settings(max_examples=60, deadline=None)
@given(errors, errors, st.floats(0.1, 3.0), st.floats(0.0, 2.0))
@example(np.full((N + 1, 3), 0.5), np.full((N + 1, 3), 2.0), 1.0, 1.0)  # Δ < 0
@example(np.full((N + 1, 3), 0.5), np.full((N + 1, 3), -1.0), 1.0, 1.0)  # Δ > 0
@example(np.full((N + 1, 3), -0.5), np.full((N + 1, 3), 1.0), 1.0, 1.0)  # Δ < 0, e < 0
def test_sign_safe_tanh_gain_stays_between_k_and_one_plus_mu_k(now, before, k, mu):
    for which in ("e", "ed"):
        kp, kd = (k, 0.0) if which == "e" else (0.0, k)
        law = SignSafeTanhLaw(kp=kp, kd=kd, mu=mu, lead_time=0.0, qfilter=None)
        for prev in (None, before):  # the first update (Δ = e) and a later one
            gain = _gains(law, now, prev, which)
            assert np.all(gain >= k * (1 - 1e-9)), gain.min()
            assert np.all(gain <= (1 + mu) * k * (1 + 1e-9)), gain.max()


def test_sign_safe_tanh_gain_grows_with_the_size_of_the_change_either_sign():
    law = SignSafeTanhLaw(kp=1.0, kd=0.0, mu=1.0, lead_time=0.0, qfilter=None)
    now = np.full((N + 1, 3), 0.5)
    up = _gains(law, now, now - 1.0, "e")  # Δe = +1
    down = _gains(law, now, now + 1.0, "e")  # Δe = -1
    same = _gains(law, now, now, "e")  # Δe = 0
    assert np.allclose(up, 1 + np.tanh(1.0)) and np.allclose(down, up)
    assert np.allclose(same, 1.0)
