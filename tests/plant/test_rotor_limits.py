"""The rotors deliver what the vehicle can: each force inside [F_min, F_max], any command."""

from dataclasses import replace

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from quadilc.plant.integrators import rk4_period
from quadilc.plant.mixer import input_from_forces
from quadilc.plant.params import QuadrotorParams

P = QuadrotorParams.paper()
LAGGED = replace(P, motor_time_constant=0.03)
commands = arrays(float, 4, elements=st.floats(-100, 100, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(commands)
@example(np.array([30.0, 0.0, 0.0, 0.0]))  # far above 4 F_max: every rotor saturates high
@example(np.array([-30.0, 0.0, 0.0, 0.0]))  # pulling down: every rotor stops at 0
@example(np.array([8.0, 20.0, -20.0, 1.0]))  # huge moments at hover thrust
def test_rotor_forces_stay_within_their_range_under_any_command(u):
    for params in (P, LAGGED):
        rotor = np.full(4, params.weight / 4)
        for _ in range(3):  # the lagged rotors approach their (clipped) targets
            _, rotor = rk4_period(params, np.zeros(12), rotor, u, np.zeros((21, 6)), 0.001)
            assert np.all(rotor >= params.min_rotor_thrust)
            assert np.all(rotor <= params.max_rotor_thrust)


def test_an_oversized_thrust_command_gives_the_full_thrust_and_no_more():
    _, rotor = rk4_period(P, np.zeros(12), np.full(4, P.weight / 4), np.array([30.0, 0, 0, 0]),
                          np.zeros((21, 6)), 0.001)
    assert np.allclose(rotor, P.max_rotor_thrust)
    assert input_from_forces(rotor, P)[0] == 4 * P.max_rotor_thrust
