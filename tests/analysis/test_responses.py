"""Step metrics, gust recovery and trial statistics against what they are defined to be."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from quadilc.analysis.responses import (
    ResponseSettings,
    fly_gust,
    fly_step,
    step_metrics,
    trial_statistics,
)
from quadilc.control.base import ControlDiagnostics
from quadilc.experiments.registry import make_controller
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.result import ExitKind, ExitStatus, TrialResult

VEHICLE = QuadrotorParams.paper()
DT = 1e-4  # sampling of the analytic responses: the metrics' interpolation error is below it


def test_first_order_step_metrics_are_the_analytic_ones():
    tau = 0.3
    t = np.arange(0, 5.0, DT)
    y = 1.0 - np.exp(-t / tau)
    m = step_metrics(t, 0.5 * y, 0.5)  # a 0.5 m step: normalized by its size
    assert m.rise_time == pytest.approx(tau * math.log(9.0), abs=DT)
    assert m.overshoot == 0.0
    assert m.settling_time == pytest.approx(tau * math.log(50.0), abs=DT)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_step_metrics_are_the_analytic_ones(zeta):
    wn = 4.0
    wd = wn * math.sqrt(1 - zeta ** 2)

    def y(t):
        return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                             + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))

    t = np.arange(0, 20.0, DT)
    m = step_metrics(t, -2.0 * y(t), -2.0)  # a negative step works alike
    assert m.overshoot == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)),
                                        abs=1e-3)
    assert m.peak_time == pytest.approx(math.pi / wd, abs=DT)
    t10 = brentq(lambda s: y(s) - 0.1, 0.0, math.pi / wd)
    t90 = brentq(lambda s: y(s) - 0.9, 0.0, math.pi / wd)
    assert m.rise_time == pytest.approx(t90 - t10, abs=2 * DT)
    # the settling time: the last time |y − 1| = 2 %, found on the analytic envelope's side
    err = np.abs(y(t) - 1.0)
    last = t[np.nonzero(err > 0.02)[0][-1]]
    exact = brentq(lambda s: abs(y(s) - 1.0) - 0.02, last, last + 0.01)
    assert m.settling_time == pytest.approx(exact, abs=DT)


def test_a_response_still_outside_the_band_has_no_settling_time():
    t = np.arange(0, 1.0, 0.01)
    m = step_metrics(t, 0.5 * t, 1.0)  # reaches only 50 %
    assert m.settling_time is None and m.rise_time is None


def _constructed(steps=10, saturated=3, slack=2, failures=1) -> TrialResult:
    times = np.arange(steps + 1) * 0.01
    states = np.zeros((steps + 1, 12))
    states[:, 0] = 0.01 * np.arange(steps + 1)  # x error grows 1 cm per period
    states[4, 1] = -0.2  # one y excursion of 20 cm
    reference = np.zeros((steps + 1, 3))
    inputs = np.tile([VEHICLE.weight, 0.0, 0.0, 0.0], (steps, 1))
    inputs[:, 0] += 0.5  # 0.5 N over the weight throughout
    inputs[3, 1] = -1.0  # one roll command of 1 N
    inputs[7, 3] = 0.02  # one yaw moment of 0.02 N m
    diag = ControlDiagnostics(steps=steps, saturated_steps=saturated, slack_steps=slack,
                              qp_failures=failures)
    return TrialResult(times=times, states=states, reference=reference,
                       reference_yaw=np.zeros(steps + 1), inputs=inputs,
                       applied_inputs=inputs.copy(), disturbances=np.zeros((steps, 6)),
                       status=ExitStatus(ExitKind.COMPLETED), diagnostics=diag)


def test_statistics_of_a_constructed_trial():
    s = trial_statistics(_constructed(), VEHICLE)
    assert s.saturation_fraction == pytest.approx(0.3)
    assert s.saturated_steps == 3
    assert s.slack_fraction == pytest.approx(0.2)
    assert s.slack_steps == 2 and s.qp_failures == 1 and s.steps == 10
    errs = np.array([math.hypot(0.01 * k, 0.2 if k == 4 else 0.0) for k in range(11)])
    assert s.peak_error == pytest.approx(errs.max())
    assert s.rms_error == pytest.approx(math.sqrt(np.mean(errs ** 2)))
    assert s.effort_peak == pytest.approx((0.5, 1.0, 0.0, 0.02))
    assert s.effort_rms == pytest.approx((0.5, math.sqrt(1 / 10), 0.0, math.sqrt(0.02 ** 2 / 10)))
    assert s.status == "completed" and s.duration == pytest.approx(0.1)


def test_statistics_of_a_trial_without_steps_have_no_fractions():
    s = trial_statistics(_constructed(saturated=0, slack=0, failures=0), VEHICLE)
    assert s.saturation_fraction == 0.0
    empty = _constructed()
    empty.diagnostics.steps = 0
    assert trial_statistics(empty, VEHICLE).saturation_fraction is None


def test_statistics_refuse_a_nonfinite_trial():
    bad = _constructed()
    bad.states[3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        trial_statistics(bad, VEHICLE)


@pytest.fixture(scope="module")
def mpc():
    return make_controller("mpc", Lemniscate(), VEHICLE, 0.01, 20.0)


def test_a_flown_step_reports_what_its_log_shows(mpc):
    r = fly_step(mpc, VEHICLE, "x", ResponseSettings())
    t, x = r.trial.times, r.trial.states[:, 0]
    after = t >= r.at
    m = r.metrics
    assert r.statistics.status == "completed"
    # recomputed from the log: the peak, and the last sample outside the 2 % band
    y = x[after] / r.size
    assert m.overshoot == pytest.approx(100 * (y.max() - 1), rel=1e-12)
    outside = np.nonzero(np.abs(y - 1) > 0.02)[0][-1]
    ts = t[after] - r.at
    assert ts[outside] <= m.settling_time <= ts[outside + 1]
    assert 0 < m.rise_time < m.settling_time
    # the x step couples little into y and z, and the step's error is the whole step at first
    assert r.cross_axis_peak < 0.05 * r.size
    assert r.statistics.peak_error == pytest.approx(r.size, rel=1e-9)


def test_a_flown_gust_recovers_as_its_log_shows(mpc):
    s = ResponseSettings()
    g = fly_gust(mpc, VEHICLE, s)
    t = g.trial.times
    dev = np.linalg.norm(g.trial.position_error, axis=1)
    assert dev[t < g.at].max() < 1e-9  # hover is held exactly until the gust
    assert g.peak_deviation == pytest.approx(dev.max())
    assert g.peak_deviation > s.recovery_band
    back = g.at + g.length + g.recovery_time
    assert np.all(dev[t > back + 1e-9] <= s.recovery_band)
    assert np.any(dev[(t < back) & (t >= g.at + g.length)] > s.recovery_band)


def test_response_settings_are_checked():
    with pytest.raises(ValueError, match="step_flight"):
        ResponseSettings(step_at=5.0, step_flight=4.0)
    with pytest.raises(ValueError, match="gust_force"):
        ResponseSettings(gust_force=(1.0, 2.0))
    with pytest.raises(ValueError, match="axis"):
        fly_step(make_controller("pid", Lemniscate(), VEHICLE), VEHICLE, "w",
                 ResponseSettings())
