"""The learning step rehearsed offline on the identified vehicle (learning/rehearsal.py)."""

import numpy as np
import pytest

from quadilc.experiments.config import load_config, parse_config, read_toml
from quadilc.learning import rehearsal
from quadilc.learning.identification import IdentificationSettings
from quadilc.learning.laws import LearningStep
from quadilc.sim.runner import run_trial


def _targets(r3):
    """Issue 13, item 4: never worse than the trial before (2 %), <= 10 mm 3-D at trial 5,
    <= 5 mm at trial 10."""
    assert np.all(r3[1:] <= 1.02 * r3[:-1]), r3
    assert r3[4] <= 0.010 and r3[9] <= 0.005, r3


def test_a_rehearsal_with_the_flown_feedforward_replays_the_trial():
    """The disturbance the trial showed, replayed as forces and moments on the identified
    vehicle, reproduces the flight: what the learning's rehearsals start from."""
    raw = read_toml("configs/mismatch-lighter.toml")
    raw["grid"] = {**raw.get("grid", {}), "duration": 6.0}
    cfg = parse_config(raw, "short")
    ctl = cfg.controller("mpc-ilc")
    run_trial(cfg.scenario, ctl, trial=0)
    rec = ctl.last_record
    params = ctl.identified.params(ctl.feedback.model)
    d = rehearsal.disturbance_estimate(rec.states, rec.commands, params, rec.control_period)
    assert d.shape == (rec.steps, 6) and np.all(np.isfinite(d))
    flight = rehearsal.fly(ctl.feedback, params, (rec.states[0], rec.controller_states[0]),
                           rec.feedforward, d)
    assert flight.finite and flight.states.shape == (rec.steps + 1, 12)
    gap = flight.states[:rec.steps, :3] - rec.states[:, :3]
    assert np.sqrt(np.mean(np.sum(gap ** 2, axis=1))) <= 1e-3  # 1 mm, on a 161 mm error
    # without the replayed disturbance it does not: the replay is what carries it
    bare = rehearsal.fly(ctl.feedback, params, (rec.states[0], rec.controller_states[0]),
                         rec.feedforward, np.zeros_like(d))
    gap = bare.states[:rec.steps, :3] - rec.states[:, :3]
    assert np.sqrt(np.mean(np.sum(gap ** 2, axis=1))) > 1e-2


def test_rehearsal_settings_are_checked():
    with pytest.raises(ValueError, match="rehearsal"):
        IdentificationSettings(rehearsal=-1)
    with pytest.raises(ValueError, match="worthwhile"):
        IdentificationSettings(worthwhile=-0.1)


@pytest.mark.parametrize("case", ["lighter", "heavier", "inertia", "lag"])
def test_mpc_ilc_meets_the_mismatch_targets(case):
    """Plant 20 % lighter / heavier than the model, inertia +20 %, unmodelled 30 ms lag
    (paper preset, 10 trials): monotone within 2 %, no rollback, <= 10 mm at trial 5,
    <= 5 mm at trial 10."""
    cfg = load_config(f"configs/mismatch-{case}.toml")
    ctl = cfg.controller("mpc-ilc")
    r3 = np.array([run_trial(cfg.scenario, ctl, trial=j).rmse_3d() for j in range(10)])
    assert not any(e.rolled_back for e in ctl.events)
    _targets(r3)


INERTIA_UP = {"Ix": 0.050544, "Iy": 0.050544, "Iz": 0.09906}  # the paper's x 1.2


@pytest.mark.parametrize("vehicle,inertia_scale,reference", [
    ({"mass": 0.72, "thrust_to_weight": 2.5 / 0.9, **INERTIA_UP}, 1 / 1.2, "lemniscate"),
    ({"mass": 0.64, "thrust_to_weight": 3.125}, 1.0, "circle"),
])
def test_mpc_ilc_meets_them_on_a_mismatch_no_config_lists(vehicle, inertia_scale, reference):
    """Mass −10 % with roll/pitch inertia +20 % on the lemniscate, and the 20 % lighter
    vehicle on a circle: the same targets (the mechanism, not a fit to the configs)."""
    raw = read_toml("configs/mismatch-lighter.toml")
    raw["vehicle"] = {"preset": "paper", **vehicle}
    raw["model"] = {"mass_scale": 0.8 / vehicle["mass"], "inertia_scale": inertia_scale}
    raw["reference"] = {"type": reference}
    cfg = parse_config(raw, "unlisted")
    ctl = cfg.controller("mpc-ilc")
    r3 = np.array([run_trial(cfg.scenario, ctl, trial=j).rmse_3d() for j in range(10)])
    assert not any(e.rolled_back for e in ctl.events)
    _targets(r3)


def test_the_feedback_follows_a_sagging_battery_not_the_model_offset(tmp_path):
    """Thrust −1 % per trial: the feedback's mass follows the drift (the loop the
    feedforward was learned in is kept), and a saved memory carries it."""
    raw = read_toml("configs/mismatch-lighter.toml")
    raw["grid"] = {**raw.get("grid", {}), "duration": 6.0}
    raw["variation"] = {"thrust_drift": -0.01}
    cfg = parse_config(raw, "sagging")
    ctl = cfg.controller("mpc-ilc")
    for j in range(5):
        run_trial(cfg.scenario, ctl, trial=j)
    # 20 % lighter than the model, losing 1 % a trial: the offset is not followed, the
    # drift since the first trial is, set for the next trial's vehicle (trial 5 delivers
    # 0.99⁵ of the first one's thrust), to within 1 % of it; the roll and pitch inertias
    # with it (the moments are thrust differences)
    assert ctl.nominal_model.mass == pytest.approx(0.8)
    follows = ctl.feedback.model.mass / 0.8
    assert follows == pytest.approx(0.99 ** -5, rel=0.01), follows
    assert ctl.feedback.model.Ix / ctl.nominal_model.Ix == pytest.approx(follows)
    ctl.save(tmp_path / "m.npz")
    later = cfg.controller("mpc-ilc")
    later.load(tmp_path / "m.npz")
    assert later.feedback.model == ctl.feedback.model and later._drift == ctl._drift
    # a vehicle that does not drift keeps the feedback's model
    steady = parse_config({**raw, "variation": {}}, "steady")
    ctl = steady.controller("mpc-ilc")
    for j in range(4):
        run_trial(steady.scenario, ctl, trial=j)
    assert ctl.feedback.model == ctl.nominal_model


def test_gauss_newton_stops_when_no_rehearsed_step_is_worth_it():
    """On a rehearsal that is exactly the lifted model (a linear loop), the first step
    reaches the optimum; the next one cannot gain the worthwhile fraction, so the search
    ends there after one more linearization and its three tries (whole, half, quarter)."""
    from quadilc.learning.lifted import LTVModel, NormOptimalSolver

    rng = np.random.default_rng(0)
    n, nz, f = 12, 4, 3
    model = LTVModel(0.5 * rng.normal(size=(n, nz, nz)) / np.sqrt(nz),
                     rng.normal(size=(n, nz, f)))
    e0 = rng.normal(size=(n + 1, 3))
    flight = rehearsal.Rehearsed(np.zeros((n + 1, 12)), np.zeros((n, 1)), True)

    def rehearse(ff):
        return e0 - model.apply(ff), flight

    def linearize(_flight, _ff):
        return model

    ff0 = np.zeros((n, f))
    start = (ff0, rehearse(ff0), float(np.sum(e0 ** 2)))
    found = rehearsal.gauss_newton(rehearse, linearize, (1e-6, 1e-6), start,
                                   np.zeros_like(e0), 1e3, 4, 0.02)
    assert found.moved and found.linearizations == 2 and found.flights == 4
    assert found.cost < 0.5 * start[2]
    np.testing.assert_allclose(found.feedforward,
                               NormOptimalSolver.factor(model, 1e-6, 1e-6).step(e0))



def test_gauss_newton_damps_a_step_the_model_promised_and_the_rehearsal_denied(monkeypatch):
    """A rehearsal right to first order and wrong for large steps (a cubic term): the
    undamped step, whole, halved and quartered, overshoots; the model promised it, so the
    step is solved again with the regularization raised (Levenberg-Marquardt), and a
    damped step is accepted. Without the damping the search does not move."""
    from quadilc.learning.lifted import LTVModel

    n, c, cubic = 12, 0.033, 200.0
    # no memory between samples: Δy_{k+1} = c Δf_k, so a regularization λ scales the step's
    # output by c² / (c² + λ): ≈ 1 undamped, 0.92 at 1e-4, 0.1 at 1e-2
    model = LTVModel(np.zeros((n, 3, 3)), np.tile(c * np.eye(3), (n, 1, 1)))
    e0 = np.ones((n + 1, 3))
    flight = rehearsal.Rehearsed(np.zeros((n + 1, 12)), np.zeros((n, 1)), True)

    def rehearse(ff):
        y = model.apply(ff)
        return e0 - y - cubic * y ** 3, flight

    def linearize(_flight, _ff):
        return model

    ff0 = np.zeros((n, 3))
    start = (ff0, rehearse(ff0), float(np.sum(e0 ** 2)))
    search = (rehearse, linearize, (1e-6, 1e-6), start, np.zeros_like(e0), 1e3, 4, 0.01)
    found = rehearsal.gauss_newton(*search)
    assert found.moved and found.cost < 0.5 * start[2]
    # the first iteration: three undamped tries, then 1e2 and 1e4 (accepted)
    assert found.flights >= 5
    # the damped factorizations are not kept with the model (one per level at 200k
    # samples is 370 MB)
    assert list(model.factored) == [(1e-6, 1e-6)]
    undamped = rehearsal.gauss_newton(*search, damp=False)
    assert not undamped.moved and undamped.flights == 3
    monkeypatch.setattr(rehearsal, "DAMPING", ())
    assert not rehearsal.gauss_newton(*search).moved


def test_mpc_ilc_learns_on_a_loop_at_its_tilt_limit():
    """Twice the Hummingbird's drag on the rigid-body plant, which the model does not have:
    the path needs more tilt than the cascade's limit for part of the trial, and the lifted
    model at that limit mispredicts every undamped step (before the damped steps, 493, 486,
    486, 486 mm on 6 s, the same step refused every trial). Every trial must be better
    than the one before, and the fourth below half the first."""
    raw = read_toml("configs/rigid-body.toml")
    raw["vehicle"] = {**raw["vehicle"], "drag_scale": 2.0}
    raw["grid"] = {**raw.get("grid", {}), "duration": 6.0}
    cfg = parse_config(raw, "drag-2")
    ctl = cfg.controller("mpc-ilc")
    r3 = np.array([run_trial(cfg.scenario, ctl, trial=j).rmse_3d() for j in range(4)])
    assert np.all(r3[1:] < r3[:-1]), r3
    assert r3[3] < 0.5 * r3[0], r3


@pytest.mark.parametrize("fraction", [1.0, 0.6, 0.5, 0.2])
def test_the_search_is_damped_only_where_most_of_the_error_repeats(monkeypatch, fraction):
    """Where most of the last trial's error does not repeat (the step fraction C / (C + ν)
    at or below 1/2), a damped search would fit the rehearsed realization of it: the
    rehearsal searches undamped there, damped elsewhere."""
    cfg = _short("paper")
    ctl = cfg.controller("mpc-ilc")
    seen = []
    search = rehearsal.gauss_newton

    def spy(*args, **kwargs):
        seen.append(kwargs.get("damp", True))
        return search(*args, **kwargs)

    monkeypatch.setattr(rehearsal, "gauss_newton", spy)
    rec = run_trial(cfg.scenario, ctl, trial=0)
    assert rec.status.ok and seen == [True]  # the first update: nothing measured, fraction 1
    step = ctl._previous
    seen.clear()
    ctl._rehearsed(ctl.last_record, LearningStep(1, 1.0, step, ctl.memory, ctl.linearize),
                   fraction)
    assert seen == [fraction > 0.5]

def _short(name):
    raw = read_toml(f"configs/{name}.toml")
    raw["grid"] = {**raw.get("grid", {}), "duration": 6.0}
    return parse_config(raw, "short")


def test_a_rehearsed_update_does_not_compute_the_step_it_replaces(monkeypatch):
    """The rehearsal finds the step: the law's own step on the lifted model (and the flown
    loop's linearization for it, half the update's cost) is never computed. Where the
    rehearsal fails to stay finite, the law's step is what is taken."""
    from quadilc.learning.laws import NormOptimalLaw

    cfg = _short("mismatch-lighter")
    law_update = NormOptimalLaw.update

    def not_here(*args, **kwargs):
        raise AssertionError("the law's own step was computed beside the rehearsal")

    monkeypatch.setattr(NormOptimalLaw, "update", not_here)
    ctl = cfg.controller("mpc-ilc")
    first = run_trial(cfg.scenario, ctl, trial=0).rmse_3d()
    assert ctl.memory.step is not None and ctl.memory.model is None
    assert run_trial(cfg.scenario, ctl, trial=1).rmse_3d() < 0.2 * first  # it learned

    calls = []

    def counted(self, ff, record, step):
        calls.append(step.trial)
        return law_update(self, ff, record, step)

    def diverged(*args, **kwargs):
        return rehearsal.Rehearsed(np.zeros((1, 12)), np.zeros((1, 1)), False)

    monkeypatch.setattr(NormOptimalLaw, "update", counted)
    monkeypatch.setattr(rehearsal, "fly", diverged)
    ctl = cfg.controller("mpc-ilc")
    run_trial(cfg.scenario, ctl, trial=0)
    assert calls == [0] and ctl.memory.model is not None
    assert np.any(ctl.feedforward != 0.0)


class _Delegating:
    """A law of another type: the norm-optimal law's step and, optionally, its terms."""

    name = "delegating"

    def __init__(self, inner, hands_terms):
        self.inner, self.hands_terms, self.updates = inner, hands_terms, 0

    def update(self, ff, record, step):
        self.updates += 1
        return self.inner.update(ff, record, step)

    def lifted(self, pos, vel, record, later=False):
        return self.inner.lifted(pos, vel, record, later)

    def rehearsal_terms(self, record, step):
        return self.inner.rehearsal_terms(record, step) if self.hands_terms else None


@pytest.mark.parametrize("inner,hands_terms,rehearsed", [
    ("trust", True, True),
    ("trust", False, False),  # the law says no
    ("qfilter", True, False),  # its filtered step is not the optimum found elsewhere
    ("kalman", True, False),  # it learns from an estimate, not the record
])
def test_whether_the_rehearsal_finds_the_step_is_the_laws_to_say(inner, hands_terms, rehearsed):
    """The controller asks the law (``rehearsal_terms``), whatever its type: a law of another
    class handing its terms is rehearsed and its own step never computed; a law returning
    None takes its own step."""
    from quadilc.learning.filters import QFilter
    from quadilc.learning.laws import NormOptimalLaw, TrialKalman, TrustRegion

    laws = {"trust": NormOptimalLaw(trust=TrustRegion()),
            "qfilter": NormOptimalLaw(trust=TrustRegion(), qfilter=QFilter(5.0)),
            "kalman": NormOptimalLaw(trust=TrustRegion(), kalman=TrialKalman())}
    cfg = _short("mismatch-lighter")
    ctl = cfg.controller("mpc-ilc")
    ctl.law = law = _Delegating(laws[inner], hands_terms)
    run_trial(cfg.scenario, ctl, trial=0)
    assert law.updates == (0 if rehearsed else 1)
    assert np.any(ctl.feedforward != 0.0)
    assert (ctl.memory.step is not None) == (inner != "kalman")
