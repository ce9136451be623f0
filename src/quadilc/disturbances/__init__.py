"""Disturbance and measurement-noise models for the quadrotor plant.

A disturbance maps a time grid to samples ``d = [dx, dy, dz, dphi, dtheta, dpsi]`` (world-frame
forces in N, torques in N*m), shape ``(len(times), 6)``, entering the plant as ``-d/m`` and
``-d/I``; see :mod:`quadilc.disturbances.base` for the conventions and seeding rules.

Models: :class:`PaperDisturbance` (``10 + 20 sin(2 pi t)`` on every channel), :class:`Constant`,
:class:`Sinusoid`, :class:`Step`, :class:`Zero`, :class:`DrydenGust` (stochastic wind),
:class:`Sum` (composition), and :class:`MeasurementNoise` for the measured 12-state.
Config boundary: :data:`DISTURBANCES`, :func:`make_disturbance`, :func:`make_measurement_noise`.
"""

from quadilc.disturbances.base import N_CHANNELS, N_STATES, Disturbance
from quadilc.disturbances.deterministic import (
    Constant,
    PaperDisturbance,
    Scaled,
    Sinusoid,
    Step,
    Sum,
    Zero,
)
from quadilc.disturbances.dryden import DrydenGust
from quadilc.disturbances.noise import MeasurementNoise
from quadilc.disturbances.registry import (
    DISTURBANCES,
    make_disturbance,
    make_measurement_noise,
)

__all__ = [
    "DISTURBANCES",
    "N_CHANNELS",
    "N_STATES",
    "Constant",
    "Disturbance",
    "DrydenGust",
    "MeasurementNoise",
    "PaperDisturbance",
    "Sinusoid",
    "Step",
    "Scaled",
    "Sum",
    "Zero",
    "make_disturbance",
    "make_measurement_noise",
]
