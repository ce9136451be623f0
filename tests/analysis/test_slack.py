"""FLAG_SLACK is set exactly when the MPC's soft output bound needs its slack.

The axis MPC's QP is posed here again from its definition (quadilc.control.mpc's docstring):
moves δ_0..δ_{M−1} (held after M) and one slack ε on a double integrator at the prediction
period; cost Σ q e_i² + q_rate ė_i² + r Σ δ_j² + ρ ε²; |δ_j| within the input bounds;
|e_i| ≤ e_max + ε, ε ≥ 0. It is solved by SLSQP, independently of the controller's own
active-set solver, and the flag of the controller's step must say ε* > 0 exactly there.
"""

import numpy as np
import pytest

from quadilc.analysis.responses import ResponseSettings, fly_step
from quadilc.control.base import FLAG_SLACK, ControlDiagnostics, step_controller
from quadilc.control.controllers import CascadeSettings, FeedbackController, command_limits
from quadilc.control.mpc import MPCSettings
from quadilc.experiments.registry import ATTITUDE_MPC, make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover, Lemniscate

VEHICLE = QuadrotorParams.paper()
TIGHT = MPCSettings(period=0.1, horizon=10, control_horizon=5, q=1.0, r=0.1, error_bound=0.05)
SETTINGS = CascadeSettings(position=TIGHT, attitude=ATTITUDE_MPC)


def slack_by_definition(e0: float, s: MPCSettings, lo: float, hi: float) -> float:
    """ε* of the axis MPC from a position error e0 at rest (no disturbance estimate)."""
    daqp = pytest.importorskip("daqp")
    p, m, tp = s.horizon, s.control_horizon, s.period

    def predict(z):  # (p, 2): [e_i, ė_i], i = 1..p, affine in the moves z (M,)
        e, v, out = e0, 0.0, []
        for i in range(p):
            a = z[min(i, m - 1)]
            e, v = e + tp * v + 0.5 * tp * tp * a, v + tp * a
            out.append((e, v))
        return np.array(out)

    free = predict(np.zeros(m))
    gain = np.stack([predict(np.eye(m)[j]) - free for j in range(m)], axis=-1)  # (p, 2, M)
    w = np.array([s.q, s.q_rate])
    h = np.zeros((m + 1, m + 1))
    f = np.zeros(m + 1)
    for i in range(p):
        for r in range(2):
            h[:m, :m] += 2 * w[r] * np.outer(gain[i, r], gain[i, r])
            f[:m] += 2 * w[r] * free[i, r] * gain[i, r]
    h[:m, :m] += 2 * s.r * np.eye(m)
    h[m, m] = 2 * s.rho
    # soft output bounds −e_max − ε ≤ e_i ≤ e_max + ε, as two one-sided rows each
    a = np.vstack([np.hstack([gain[:, 0], -np.ones((p, 1))]),
                   np.hstack([-gain[:, 0], -np.ones((p, 1))])])
    upper = np.r_[s.error_bound - free[:, 0], s.error_bound + free[:, 0]]
    bu = np.r_[np.full(m, hi), 1e30, upper]
    bl = np.r_[np.full(m, lo), 0.0, np.full(2 * p, -1e30)]
    x, _, exitflag, _ = daqp.solve(h, f, a, bu, bl, np.zeros(m + 1 + 2 * p, dtype=np.int32),
                                   primal_tol=1e-12)
    assert exitflag == 1, exitflag
    return float(x[m])


def test_the_slack_flag_marks_exactly_the_solves_that_need_the_slack():
    ctl = FeedbackController(Hover(), VEHICLE, SETTINGS, 0.01, "mpc-tight", 1.0)
    pos_lim, _ = command_limits(VEHICLE, SETTINGS)
    lo, hi = pos_lim[2]
    law = ctl.bundle.position  # the z axis is solved last: its solution stays in the data
    outcomes = []
    # a coarse sweep and a fine one across the onset of the slack (near 5 cm + reach)
    for e0 in np.r_[np.linspace(-0.6, 0.6, 25), np.linspace(0.04, 0.1, 61)]:
        meas = np.zeros(12)
        meas[2] = 1.0 + e0
        cs = ctl.new_state()
        u = np.empty(4)
        flags = int(step_controller(ctl.bundle, 0, meas, cs, np.zeros(3), u))
        eps = slack_by_definition(float(e0), TIGHT, lo, hi)
        assert law.mpc.z[TIGHT.control_horizon] == pytest.approx(eps, abs=1e-6), e0
        if eps > 1e-6:
            assert flags & FLAG_SLACK, (e0, eps)
        elif eps < 1e-10:
            assert not flags & FLAG_SLACK, (e0, eps)
        outcomes.append((bool(flags & FLAG_SLACK), eps))
    assert any(f for f, _ in outcomes) and not all(f for f, _ in outcomes)
    # the onset was resolved: set at a slack of under 1 % of the bound itself
    assert min(eps for f, eps in outcomes if f) < 1e-2 * TIGHT.error_bound


def test_diagnostics_count_the_slack_bit():
    d = ControlDiagnostics()
    for f in (0, FLAG_SLACK, FLAG_SLACK | 2, 2):
        d.count(f)
    assert (d.steps, d.slack_steps, d.saturated_steps) == (4, 2, 2)


def test_a_flown_step_counts_slack_only_where_the_bound_binds():
    s = ResponseSettings(step_flight=5.0)
    tight = FeedbackController(Lemniscate(), VEHICLE, SETTINGS, 0.01, "mpc-tight", 20.0)
    stats = fly_step(tight, VEHICLE, "x", s).statistics
    # a 0.5 m step against a 5 cm soft bound: the slack is needed until the error is back
    assert 0 < stats.slack_steps < stats.steps
    assert stats.slack_fraction == pytest.approx(stats.slack_steps / stats.steps)
    for name in ("mpc", "pid"):  # the registered MPC's 3 m bound never binds; PID has none
        ctl = make_controller(name, Lemniscate(), VEHICLE, 0.01, 20.0)
        assert fly_step(ctl, VEHICLE, "x", s).statistics.slack_steps == 0
