import numpy as np
import pytest

from quadilc.experiments.feasibility import feasible_gains, required_rotor_forces
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Lemniscate

P = QuadrotorParams.paper()


def test_paper_disturbance_as_written_needs_negative_thrust():
    forces = required_rotor_forces(P, Lemniscate(), np.ones(6), 20.0)
    assert forces.min() < 0.0


def test_feasible_gains_are_the_largest_within_the_margin():
    gains = feasible_gains(P, Lemniscate(), 20.0)
    assert 0.01 < gains[0] < 0.1 and gains[0] == gains[1] == gains[2]
    inside = required_rotor_forces(P, Lemniscate(), np.r_[gains[:3], 0, 0, 0], 20.0)
    assert inside.min() >= 0.25 * P.max_rotor_thrust - 1e-9
    outside = required_rotor_forces(P, Lemniscate(), np.r_[gains[:3] * 1.05, 0, 0, 0], 20.0)
    assert outside.min() < 0.25 * P.max_rotor_thrust or outside.max() > 0.75 * P.max_rotor_thrust
    # the shipped paper preset stays within what is feasible
    assert gains[0] >= 0.027 - 1e-3 and gains[3] >= 0.0019


def test_no_limits_means_no_feasibility_question():
    with pytest.raises(ValueError, match="params"):
        feasible_gains(QuadrotorParams.paper_literal(), Lemniscate(), 20.0)
