"""Loop bandwidths from the actuators a scenario gives: one rule for bounded and unbounded.

The registered loop tunings (``experiments/registry.py``) are *nominal*: an attitude loop of
about :data:`NOMINAL_ATTITUDE_BANDWIDTH` rad/s and a position loop a time-scale separation
below it. What an attitude loop may ask for is set by the angular acceleration the rotors can
give around hover, α_max (rad/s², :func:`attitude_authority`, times the share the loop may
use): a loop of natural frequency ω asks for about ω² θ_ref to correct an attitude error
θ_ref, so the actuators allow

    ω_act = sqrt(α_max / θ_ref),

and the control rate bounds any loop at ω_rate = :data:`RATE_FRACTION` / T (a discrete loop
whose ω T approaches 1 loses its phase margin). The bandwidth scale of both loops is

    s = 2^⌊log₂ max(1, min(ω_act, ω_rate) / ω_nominal)⌋:

the nominal tuning is the floor (it is what a bounded vehicle like the paper preset's has:
ω_act ≈ 6 rad/s there, so s = 1 and nothing changes), and a vehicle whose actuators allow
more (the paper-literal model has no limits, α_max = ∞) gets loops up to the control rate's
bound. s moves in whole octaves, so that a controller model a few tens of percent off (the
`realistic` preset's is 20 % heavier, which moves ω_act by 9 %) does not retune the loops:
measured, retuning by that 9 % made `realistic`'s learning worse (0.051 against 0.042 m at
trial 20). Both loops scale by the same s, which keeps their time-scale separation; each law
scales as time does (:func:`scaled_law`): gains on e by s², on ė by s, prediction steps and
estimator time constants by 1/s.
"""

from __future__ import annotations

import math
from dataclasses import replace

from quadilc.control.loop_laws import LoopLaw, PIDGains, SMCGains
from quadilc.control.mpc import MPCSettings
from quadilc.plant.params import QuadrotorParams

#: Natural frequency of the registered attitude tunings, rad/s (attitude MPC and PD:
#: ωn ≈ 6 rad/s, ζ ≈ 0.7; README fidelity table).
NOMINAL_ATTITUDE_BANDWIDTH = 6.0
#: The attitude error a loop must be able to correct with the whole authority, rad.
REFERENCE_ATTITUDE_ERROR = 0.25
#: ω T of the fastest loop the control rate allows (ω = 50 rad/s at 100 Hz).
RATE_FRACTION = 0.5


def attitude_authority(model: QuadrotorParams, fraction: float = 1.0) -> float:
    """The roll/pitch angular acceleration the rotors can give around hover, rad/s².

    ``fraction · 2 l min(F_max − F_hover, F_hover − F_min) / max(Ix, Iy)`` (``fraction``:
    the share the attitude loop may use, the cascade's ``attitude_authority``); ``inf``
    without rotor limits.
    """
    if not model.has_rotor_limits:
        return math.inf
    hover = model.weight / 4.0
    margin = min(model.max_rotor_thrust - hover, hover - model.min_rotor_thrust)
    return fraction * 2.0 * max(margin, 0.0) * model.arm_length / max(model.Ix, model.Iy)


def bandwidth_scale(model: QuadrotorParams, control_period: float,
                    fraction: float = 1.0) -> float:
    """The scale s ≥ 1 of both loops' bandwidths for ``model``'s actuators (module doc);
    ``fraction`` as in :func:`attitude_authority`."""
    w_rate = RATE_FRACTION / control_period
    w_act = math.sqrt(attitude_authority(model, fraction) / REFERENCE_ATTITUDE_ERROR)
    ratio = max(1.0, min(w_act, w_rate) / NOMINAL_ATTITUDE_BANDWIDTH)
    # in whole octaves: a model error of tens of percent (a heavier model, a weaker
    # rotor) never retunes the loops
    return float(2.0 ** math.floor(math.log2(ratio)))


def scaled_law(law: LoopLaw, scale: float, control_period: float) -> LoopLaw:
    """``law`` made ``scale`` times faster, as if time ran ``scale`` times faster.

    MPC: the prediction step divided by s (to a whole number of control periods, at least
    one; the horizon keeps its number of steps), the input weight by s⁴, the rate weight by
    s² (the same trade-off in scaled time). PID: kp·s², kd·s, ki·s³. Sliding mode: λ·s,
    K·s², k_s·s, Φ·s. The disturbance estimator of an MPC or PID: correction gain × s (its
    time constant divided by s), at most 1. A law of another type is returned unchanged.
    ``scale == 1`` returns ``law`` itself.
    """
    s = float(scale)
    if s == 1.0:
        return law
    if isinstance(law, MPCSettings):
        steps = max(1, int(round(law.period / s / control_period)))
        return replace(law, period=steps * control_period, r=law.r / s ** 4,
                       q_rate=law.q_rate / s ** 2,
                       correction_gain=min(1.0, law.correction_gain * s))
    if isinstance(law, PIDGains):
        return replace(law, kp=law.kp * s * s, kd=law.kd * s, ki=law.ki * s ** 3,
                       correction_gain=min(1.0, law.correction_gain * s))
    if isinstance(law, SMCGains):
        # the boundary layer is a width in s = ė + λe, a velocity: it scales as ė does, so
        # that the layer's gain K/Φ (1/s) scales as a rate, like λ and k_s
        return replace(law, lam=law.lam * s, gain=law.gain * s * s, linear=law.linear * s,
                       boundary=law.boundary * s)
    return law


#: Damping of the braking guard (as the nominal attitude loops', ζ ≈ 0.7-0.8).
BRAKE_DAMPING = 0.8


def brake_gains(model: QuadrotorParams, control_period: float,
                fraction: float | None) -> tuple[float, float]:
    """(ω², τ = 2ζ/ω) of the attitude loop's braking guard, ω its bandwidth (rad/s):
    nominal × :func:`bandwidth_scale` (``fraction`` None: the nominal bandwidth)."""
    s = 1.0 if fraction is None else bandwidth_scale(model, control_period, fraction)
    w = NOMINAL_ATTITUDE_BANDWIDTH * s
    return (w * w, 2.0 * BRAKE_DAMPING / w)
