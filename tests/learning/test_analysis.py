"""Every registered learning law gives its own update map to the convergence analysis."""

import numpy as np
import pytest

from quadilc.disturbances import PaperDisturbance
from quadilc.experiments.registry import LEARNING, make_controller
from quadilc.learning.analysis import analyze_learning
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import Scenario, run_trial

P = QuadrotorParams.paper()


@pytest.mark.parametrize("name", sorted(LEARNING))
def test_every_learning_controller_can_be_analyzed(name):
    sc = Scenario(P, Lemniscate(), PaperDisturbance(gains=(0.027,) * 3 + (0.0019,) * 3),
                  TimeGrid(1.0, 0.01, 10))
    ctl = make_controller(name, sc.reference, P, duration=1.0)
    run_trial(sc, ctl)
    assert ctl.last_record is not None
    a = analyze_learning(ctl, ctl.last_record, 50)
    assert a.window == 50
    assert np.isfinite(a.figures.spectral_radius) and np.isfinite(a.figures.norm)
    assert a.figures.norm >= a.figures.spectral_radius - 1e-9  # ‖T‖₂ bounds ρ(T)


def test_the_norm_optimal_map_shrinks_what_the_model_reaches():
    sc = Scenario(P, Lemniscate(), grid=TimeGrid(1.0, 0.01, 10))
    ctl = make_controller("mpc-ilc", sc.reference, P, duration=1.0)
    run_trial(sc, ctl)
    a = analyze_learning(ctl, ctl.last_record, 50)
    assert a.error_norm <= 1.0 + 1e-6  # non-expansive on reachable errors (to rounding)


def test_the_update_map_is_also_judged_on_vehicles_the_model_does_not_describe():
    sc = Scenario(P, Lemniscate(), grid=TimeGrid(1.0, 0.01, 10))
    ctl = make_controller("mpc-ilc", sc.reference, P, duration=1.0)
    run_trial(sc, ctl)
    a = analyze_learning(ctl, ctl.last_record, 50)
    assert [label for label, _ in a.robust] == ["mass -20 %", "mass +20 %", "inertia -20 %",
                                                 "inertia +20 %"]
    # the nominal loop is the model itself; another vehicle's loop is not
    assert all(c.norm != a.figures.norm for _, c in a.robust)
    # with no model error the map is the nominal one exactly
    same = analyze_learning(ctl, ctl.last_record, 50, (("none", 1.0, 1.0),))
    assert same.robust[0][1] == same.figures
