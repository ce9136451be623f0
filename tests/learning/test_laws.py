"""What each learning law promises of its update, whatever the errors are."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadilc.learning.laws import (
    LawMemory,
    LearningStep,
    PaperTanhLaw,
    PDLeadLaw,
    QFilter,
    SignSafeTanhLaw,
    SMCILCLaw,
    TrialRecord,
)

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


# ---- a model-free law's lifted form (what the convergence analysis judges) is its update


def _random_record(rng, n):
    return TrialRecord(states=np.zeros((n, 12)), controller_states=np.zeros((n, 4)),
                       feedforward=np.zeros((n, 3)), error=rng.normal(size=(n + 1, 3)),
                       error_rate=rng.normal(size=(n + 1, 3)), control_period=0.01)


@pytest.mark.parametrize("qfilter", [None, QFilter(8.0)])
@pytest.mark.parametrize("make", [
    lambda q: PDLeadLaw(kp=0.7, kd=0.3, lead_time=0.03, qfilter=q),
    lambda q: SMCILCLaw(gamma=2.0, lam=1.5, lead_time=0.03, qfilter=q),
    lambda q: SignSafeTanhLaw(kp=0.7, kd=0.3, mu=1.0, lead_time=0.03, qfilter=q),
    lambda q: PaperTanhLaw(kp=0.7, kd=0.3, mu=1.0, reading="trial"),  # no Q-filter of its own
    lambda q: PaperTanhLaw(kp=0.7, kd=0.3, mu=1.0, reading="time"),
], ids=["pd-lead", "smc-ilc", "sign-safe-tanh", "paper-trial", "paper-time"])
def test_a_model_free_law_s_lifted_form_reproduces_its_first_update(make, qfilter):
    law = make(qfilter)
    rng = np.random.default_rng(4)
    n = 40
    rec = _random_record(rng, n)
    ff = rng.normal(size=(n, 3))
    lifted = law.lifted(np.zeros((3 * n, 3 * n)), np.zeros((3 * n, 3 * n)), rec)
    e, ed = rec.error[1:n + 1].reshape(-1), rec.error_rate[1:n + 1].reshape(-1)
    expected = (lifted.q @ (ff.reshape(-1) + lifted.le @ e + lifted.lv @ ed)).reshape(n, 3)
    got = law.update(ff, rec, LearningStep.first()).feedforward
    # the last samples lead past the trial's end, where each form holds its own; sample 0
    # of a law without lead reads the error before any input acts, outside the lifted map
    keep = n - 3
    assert np.allclose(got[1:keep], expected[1:keep], atol=1e-9), np.abs(got - expected).max()


def test_the_smc_law_learns_along_its_sliding_surface():
    rng = np.random.default_rng(5)
    rec = _random_record(rng, 20)
    law = SMCILCLaw(gamma=2.0, lam=1.5, lead_time=0.0, qfilter=None)
    ff = rng.normal(size=(20, 3))
    for scale in (1.0, 0.5, 0.0):  # the safety monitor's scale on the step
        step = LearningStep(0, scale, None, LawMemory(), LearningStep.first().linearize)
        out = law.update(ff, rec, step).feedforward
        surface = rec.error_rate[:-1] + 1.5 * rec.error[:-1]
        assert np.allclose(out, ff + scale * 2.0 * surface)


def test_a_first_step_has_the_full_gain_no_history_and_no_model():
    step = LearningStep.first()
    assert step.trial == 0 and step.gain_scale == 1.0 and step.previous is None
    with pytest.raises(ValueError, match="linearize"):
        step.linearize(_random_record(np.random.default_rng(0), 5))
    model = object()
    assert LearningStep.first(lambda rec: model).linearize(None) is model
