import dataclasses

import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.config import load_config
from quadilc.experiments.registry import make_controller
from quadilc.experiments.runner import run_experiment
from quadilc.learning.analysis import convergence, iterate, norm_optimal_learning_matrix
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.laws import LawUpdate, LearningStep, PaperTanhLaw, PDLeadLaw, TrialRecord
from quadilc.learning.lifted import norm_optimal_step
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


def _lifted_double_integrator(n, dt=0.05, damping=0.3):
    # a stable, lightly damped second-order discrete plant: lower-triangular Toeplitz P
    a = np.array([[1, dt], [-dt, 1 - damping * dt]])
    b = np.array([0.5 * dt * dt, dt])
    h = [(np.linalg.matrix_power(a, k) @ b)[0] for k in range(n)]
    return np.array([[h[i - j] if i >= j else 0.0 for j in range(n)] for i in range(n)])


def _lifted_first_order(n, pole=0.5):
    # y_k = Σ pole^(k−j) u_j: its lifted P has a positive-definite symmetric part, so a small
    # proportional gain converges monotonically and a large one does not
    return np.array([[pole ** (i - j) if i >= j else 0.0 for j in range(n)] for i in range(n)])


@pytest.mark.parametrize("gain,monotone", [(0.3, True), (0.6, True), (1.5, False), (2.0, False),
                                           (5.0, False)])
def test_monotone_exactly_when_the_norm_condition_holds(gain, monotone):
    p = _lifted_first_order(40)
    lmat = gain * np.eye(40)
    c = convergence(p, lmat)
    assert c.monotone is monotone  # both branches below are exercised
    t = np.eye(40) - p @ lmat
    if monotone:
        rng = np.random.default_rng(0)
        for _ in range(20):
            norms = iterate(p, lmat, rng.normal(size=40), 6)
            assert np.all(np.diff(norms) < 0), norms
    else:
        # the top right singular vector of (I − P L) as the first error: it grows
        _, _, vt = np.linalg.svd(t)
        norms = iterate(p, lmat, vt[0], 2)
        assert norms[1] > norms[0]


def test_norm_optimal_matrix_converges_monotonically():
    p = _lifted_double_integrator(30)
    c = convergence(p, norm_optimal_learning_matrix(p, 1e-3))
    assert c.monotone and c.spectral_radius < 1


def test_lifted_model_predicts_the_nonlinear_closed_loop():
    ref = Circle()
    steps = 300
    ctl = make_controller("mpc-ilc", ref, P, duration=3.0)
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(3.0, 0.01, 10))
    assert isinstance(ctl, LearningController)
    ctl.feedforward[:] = 0.0

    class Keep:
        name = "keep"

        def update(self, ff, record, step):
            self.record = record
            return LawUpdate(ff, step.memory)

    keep = Keep()
    ctl.law = keep
    base = run_trial(sc, ctl)
    rec = keep.record
    model = ctl.linearize(rec)
    t = np.arange(steps) * 0.01
    delta = np.stack([0.05 * np.sin(2 * t), 0.05 * np.cos(3 * t), 0.03 + 0 * t], axis=1)
    ctl.feedforward = delta.copy()
    moved = run_trial(sc, ctl)
    actual = moved.states[:, :3] - base.states[:, :3]
    predicted = model.apply(delta)
    assert np.abs(actual).max() > 5e-3
    assert np.abs(actual - predicted).max() < 0.02 * np.abs(actual).max()


def test_norm_optimal_step_reduces_the_model_error():
    rng = np.random.default_rng(1)
    n, dim = 200, 8
    a = np.tile(np.eye(dim) * 0.95, (n, 1, 1))
    a[:, 0, 6] = a[:, 1, 7] = a[:, 2, 5] = 0.01
    b = np.zeros((n, dim, 3))
    b[:, 6, 0] = b[:, 7, 1] = b[:, 5, 2] = 0.01
    from quadilc.learning.lifted import LTVModel

    model = LTVModel(a, b)
    err = model.apply(rng.normal(size=(n, 3)))
    delta = norm_optimal_step(model, err, 1e-9, 1e-9)
    assert np.linalg.norm(err - model.apply(delta)) < 0.05 * np.linalg.norm(err)


def test_mpc_ilc_meets_the_paper_targets():
    cfg = load_config("configs/paper.toml")
    cfg = dataclasses.replace(cfg, controllers=("mpc-ilc",))
    rmse = run_experiment(cfg).runs["mpc-ilc"].rmse()
    # the paper's MPC-ILC row at iteration 5 (x, y, z), and never worse than the trial before
    assert np.all(rmse[4] <= [0.05, 0.04, 0.02]), rmse[4]
    r3 = np.linalg.norm(rmse, axis=1)
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3


def test_safety_monitor_rolls_back_a_diverging_law():
    ref = Circle()
    dist = PaperDisturbance(gains=(0.02,) * 3 + (0,) * 3)
    sc = Scenario(params=P, reference=ref, disturbance=dist, grid=TimeGrid(4.0, 0.01, 10))
    fb = make_controller("mpc", ref, P, duration=4.0)
    ctl = LearningController(fb, PaperTanhLaw(kp=0.0, kd=2000.0, reading="time"), 400,
                             safety=SafetySettings(growth_limit=1.1))
    results = [run_trial(sc, ctl, trial=j) for j in range(4)]
    assert any(r.diagnostics.rolled_back for r in results)
    assert results[-1].diagnostics.learning_gain < 1.0
    assert np.all(np.abs(ctl.feedforward) <= ctl.safety.max_feedforward)


def test_pd_law_shape_and_lead():
    rec = TrialRecord(states=np.zeros((10, 12)), controller_states=np.zeros((10, 37)),
                      feedforward=np.zeros((10, 3)), error=np.arange(33.0).reshape(11, 3),
                      error_rate=np.zeros((11, 3)), control_period=0.01)
    law = PDLeadLaw(kp=1.0, kd=0.0, lead_time=0.02, qfilter=None)
    out = law.update(np.zeros((10, 3)), rec, LearningStep.first()).feedforward
    assert out.shape == (10, 3)
    assert np.array_equal(out[0], rec.error[2])


def test_mpc_ilc_survives_gusts_noise_and_mass_mismatch():
    cfg = load_config("configs/realistic.toml")
    assert cfg.model.mass == pytest.approx(1.2 * cfg.scenario.params.mass)
    cfg = dataclasses.replace(cfg, controllers=("mpc-ilc",))
    run = run_experiment(cfg).runs["mpc-ilc"]
    assert len(run.trials) == 20 and all(t.status.ok for t in run.trials)
    r3 = np.array([t.rmse_3d() for t in run.trials])
    assert np.all(r3[1:] <= r3[0]), r3
    assert r3[-1] < 0.5 * r3[0]
    assert r3[-1] <= 0.042, r3  # no worse than the 0.042 m at trial 20 it flew before


def test_smc_ilc_and_robust_ilc_converge_but_stay_behind_mpc_ilc():
    cfg = load_config("configs/paper.toml")
    cfg = dataclasses.replace(cfg, controllers=("mpc-ilc", "smc-ilc", "robust-ilc"))
    runs = run_experiment(cfg).runs
    for name in ("smc-ilc", "robust-ilc"):
        r3 = np.linalg.norm(runs[name].rmse(), axis=1)
        assert np.all(np.diff(r3) < 0), (name, r3)
        assert np.all(runs["mpc-ilc"].rmse()[-1] < runs[name].rmse()[-1])


def test_analysis_of_the_flown_loop_separates_converging_from_diverging_laws():
    from quadilc.learning.analysis import analyze_learning

    ref = Circle()
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(3.0, 0.01, 10),
                  disturbance=PaperDisturbance(gains=(0.02,) * 3 + (0,) * 3))
    figures = {}
    for name in ("mpc-ilc", "mpc-ilc-paper"):
        ctl = make_controller(name, ref, P, duration=3.0)
        run_trial(sc, ctl)
        figures[name] = analyze_learning(ctl, ctl.last_record, 100)
    assert figures["mpc-ilc"].error_norm <= 1.0 + 1e-6
    assert figures["mpc-ilc"].figures.spectral_radius <= 1.0 + 1e-6
    assert figures["mpc-ilc-paper"].error_norm > 1.0


def test_safe_learning_extends_the_horizon_and_never_leaves_the_bound():
    safe = load_config("configs/safe-learning.toml")
    plain = dataclasses.replace(safe, scenario=dataclasses.replace(
        safe.scenario, bounds=dataclasses.replace(safe.scenario.bounds, stop_distance=None)))
    s_run = run_experiment(safe).runs["mpc-ilc"]
    p_run = run_experiment(plain).runs["mpc-ilc"]
    horizons = [t.times[-1] for t in s_run.trials]
    assert horizons[0] < 5.0 and horizons[-1] == pytest.approx(20.0)
    assert all(b >= a - 1e-9 for a, b in zip(horizons, horizons[1:], strict=False))
    stop = safe.scenario.bounds.stop_distance
    assert max(t.max_error() for t in s_run.trials) < stop + 0.01
    # plain learning leaves it (and converges too: what the stop buys is the bound)
    assert max(t.max_error() for t in p_run.trials) > stop
    # once whole, the trials fall: the trials stopped in the burst fitted the mass higher
    # than the whole ones after them, and that read as a sagging vehicle re-modelled the
    # feedback after a 2 mm trial; the next flew 70 mm
    r3 = [t.rmse_3d() for t in s_run.trials]
    whole = [i for i, t in enumerate(s_run.trials) if t.status.ok]
    assert whole[0] > 2 and whole == list(range(whole[0], len(r3))), r3
    later = r3[whole[1]:]
    assert all(b <= 1.02 * a for a, b in zip(later, later[1:], strict=False)), r3
    assert r3[-1] < 0.005, r3  # half the 10 mm the learning targets
    # each trial reports its own counts, also one after which the feedback is re-modelled
    assert all(t.diagnostics.steps == len(t.times) - 1 for t in s_run.trials)


def test_kalman_filter_learns_less_noise_than_the_raw_error():
    from quadilc.learning.laws import TrialKalman

    kf = TrialKalman(process_noise=1e-9, measurement_noise=1e-2)
    rng = np.random.default_rng(0)
    repeating = np.ones((11, 3)) * 0.1
    state = None
    for _ in range(30):
        state = kf.correct(state, repeating + 0.1 * rng.normal(size=(11, 3)))
        assert not state.predicted_change.any()  # no learning in this test
    assert abs(state.rms - np.sqrt(3) * 0.1) < 0.02  # the mean survives, the noise averages
    assert state.gain < 0.05


def test_mpc_ilc_kf_reports_its_estimate():
    cfg = load_config("configs/realistic.toml")
    grid = dataclasses.replace(cfg.scenario.grid, duration=3.0)
    cfg = dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, grid=grid),
                              controllers=("mpc-ilc-kf",), trials=3)
    trials = run_experiment(cfg).runs["mpc-ilc-kf"].trials
    est = [t.diagnostics.repeating_error for t in trials]
    assert all(e is not None for e in est)
    assert est[0] == pytest.approx(trials[0].rmse_3d(), rel=0.05)
