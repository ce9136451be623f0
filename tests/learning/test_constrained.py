import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import make_controller
from quadilc.learning.constrained import ConstrainedNormOptimalLaw, hat_basis
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Circle
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


def test_hat_basis_is_a_partition_of_unity():
    knots, basis = hat_basis(95, 10)
    assert knots[0] == 0 and knots[-1] <= 94
    assert np.allclose(basis[: knots[-1] + 1].sum(axis=1), 1.0)
    assert np.allclose(basis[knots], np.eye(len(knots)))


def _learn(enforce, limit=0.4, trials=3):
    ref = Circle()
    sc = Scenario(params=P, reference=ref, grid=TimeGrid(4.0, 0.01, 10),
                  disturbance=PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 2 + (0.0,)))
    fb = make_controller("mpc", ref, P, duration=4.0)
    law = ConstrainedNormOptimalLaw(feedforward_limit=(limit,) * 3, enforce=enforce)
    ctl = LearningController(fb, law, 400, safety=SafetySettings(enabled=False))
    results = [run_trial(sc, ctl, trial=j) for j in range(trials)]
    return ctl, results


def test_constrained_update_beats_its_clipped_twin_within_the_same_limit():
    c_ctl, c_res = _learn("constrain")
    k_ctl, k_res = _learn("clip")
    for ctl in (c_ctl, k_ctl):
        assert np.all(np.abs(ctl.feedforward) <= 0.4 + 1e-6)
    assert c_res[-1].rmse_3d() < 0.9 * k_res[-1].rmse_3d()
    activity = c_res[-1].diagnostics.constraint_activity
    assert 0.0 < activity <= 1.0
    assert k_res[-1].diagnostics.constraint_activity is None


def test_bad_limits_name_the_field():
    with pytest.raises(ValueError, match="feedforward_limit"):
        ConstrainedNormOptimalLaw(feedforward_limit=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="enforce"):
        ConstrainedNormOptimalLaw(enforce="hope")
