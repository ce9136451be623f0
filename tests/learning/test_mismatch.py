"""Learning that holds when the model is wrong: identification, trust-region step, monitor.

The per-config targets (issue 13, item 4) are in test_rehearsal.py."""

import numpy as np
import pytest

from quadilc.experiments.config import load_config, parse_config, read_toml
from quadilc.learning.controller import SafetySettings
from quadilc.learning.identification import IdentificationSettings, identify
from quadilc.learning.laws import StepState, TrustRegion
from quadilc.sim.runner import run_trial


def _short(path, seconds=6.0):
    raw = read_toml(path)
    raw["grid"] = {**raw.get("grid", {}), "duration": seconds}
    return parse_config(raw, "short")


@pytest.mark.parametrize("case,mass,ix", [("lighter", 0.64, 0.04212),
                                          ("inertia", 0.8, 0.050544)])
def test_identification_finds_the_vehicle_not_the_model(case, mass, ix):
    cfg = _short(f"configs/mismatch-{case}.toml")
    ctl = cfg.controller("mpc")
    learner = cfg.controller("mpc-ilc")
    run_trial(cfg.scenario, learner, trial=0)
    rec = learner.last_record
    est = identify(rec.states, rec.commands, learner.nominal_model, rec.control_period,
                   IdentificationSettings(inertia=True))
    assert est is not None
    assert est.mass == pytest.approx(mass, rel=0.01)
    assert est.inertia[0] == pytest.approx(ix, rel=0.03)  # on this flight (off by default)
    assert learner.identified is not None and learner.identified.mass == est.mass
    # a vehicle that matches its model keeps it exactly (the deadband)
    nominal = _short("configs/paper.toml")
    learner = nominal.controller("mpc-ilc")
    run_trial(nominal.scenario, learner, trial=0)
    rec = learner.last_record
    est = identify(rec.states, rec.commands, learner.nominal_model, rec.control_period)
    assert est is not None and est.mass == learner.nominal_model.mass
    assert ctl.model == learner.feedback.model  # and the feedback keeps its model


def test_identification_refuses_too_little_data_and_bad_settings():
    model = load_config("configs/paper.toml").model
    assert identify(np.zeros((40, 12)), np.zeros((40, 4)), model, 0.01) is None
    with pytest.raises(ValueError, match="bounds"):
        IdentificationSettings(bounds=(1.5, 2.0))


def test_fifty_samples_between_the_edges_are_enough_to_identify():
    """The identification needs 50 samples of the trial once its ignored edges are cut
    off (``edge`` s at each end, and the last state, which starts no period): a trial of
    exactly that many is identified, over that many samples, and one sample fewer is
    too short to tell."""
    model = load_config("configs/paper.toml").model
    dt, edge = 0.01, 50  # IdentificationSettings().edge = 0.5 s
    n = 50 + 2 * edge + 1
    t = np.arange(n) * dt
    commands = np.zeros((n, 4))
    commands[:, 0] = model.mass * model.gravity * (1.0 + 0.2 * np.sin(2 * np.pi * 0.3 * t))
    states = np.zeros((n, 12))
    # the vertical speed that thrust gives the model's vehicle (a = u1 / m - g)
    states[1:, 8] = np.cumsum(commands[:-1, 0] / model.mass - model.gravity) * dt
    est = identify(states, commands, model, dt)
    assert est is not None and est.samples == 50
    assert est.mass == model.mass  # the model's vehicle: the model is kept
    assert identify(states[:-1], commands[:-1], model, dt) is None



def test_trust_region_grows_on_a_good_prediction_and_shrinks_on_a_poor_one():
    tr = TrustRegion()
    state = StepState(gain=0.5, before=100.0, predicted=0.0)
    assert tr.next_gain(state, 5.0) == 0.75          # ρ = 0.95
    assert tr.next_gain(state, 80.0) == 0.25         # ρ = 0.2
    assert tr.next_gain(state, 40.0) == 0.5          # ρ = 0.6: kept
    assert tr.next_gain(StepState(1.0, 100.0, 0.0), 0.0) == 1.0
    assert tr.next_gain(StepState(0.1, 100.0, 0.0), 150.0) == tr.floor
    assert tr.next_gain(None, 1.0) == tr.initial
    with pytest.raises(ValueError, match="poor, good"):
        TrustRegion(poor=0.8, good=0.5)
    with pytest.raises(ValueError, match="compare"):
        SafetySettings(compare="mean")


def test_adaptive_feedback_takes_the_identified_mass_and_restarts_learning(tmp_path):
    cfg = _short("configs/mismatch-lighter.toml")
    ctl = cfg.controller("mpc-ilc-adaptive")
    first = run_trial(cfg.scenario, ctl, trial=0).rmse_3d()
    # 20 % off: the loop changed, so trial 1 is not learned from and the feedforward stays 0
    assert ctl.feedback.model.mass == pytest.approx(0.64, rel=0.01)
    assert ctl.nominal_model.mass == pytest.approx(0.8)
    assert not np.any(ctl.feedforward)
    second = run_trial(cfg.scenario, ctl, trial=1).rmse_3d()
    assert second < 0.5 * first  # the re-modelled feedback alone
    assert np.any(ctl.feedforward)
    ctl.save(tmp_path / "m.npz")
    later = cfg.controller("mpc-ilc-adaptive")
    later.load(tmp_path / "m.npz")  # the nominal model is the fingerprint; feedback restored
    assert later.feedback.model == ctl.feedback.model
    assert np.array_equal(later.feedforward, ctl.feedforward)
