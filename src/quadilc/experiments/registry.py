"""Controllers by name: the one place where strings become objects.

Feedback controllers share one cascade structure and differ in their loops' laws; learning
controllers are a feedback controller plus a law (composition). Tunings are stated here once
and are the same for every reference, disturbance and vehicle (nothing is tuned per scenario).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from quadilc.control.controllers import CascadeSettings, FeedbackController, FeedbackLaw
from quadilc.control.loop_laws import PIDGains, SMCGains
from quadilc.control.mpc import MPCSettings
from quadilc.control.se3 import SE3Settings
from quadilc.learning.constrained import ConstrainedNormOptimalLaw
from quadilc.learning.controller import LearningController, SafetySettings
from quadilc.learning.identification import IdentificationSettings
from quadilc.learning.laws import (
    LearningLaw,
    NormOptimalLaw,
    PaperTanhLaw,
    PDLeadLaw,
    RobustInverseLaw,
    SignSafeTanhLaw,
    SMCILCLaw,
    TrialKalman,
    TrustRegion,
)
from quadilc.learning.moments import AuthorityMaskedNormOptimalLaw
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Reference

#: The paper's MPC (p = 10, M = 5, q = 1, r = 0.1) on the position loop, predicting at 0.1 s.
POSITION_MPC = MPCSettings(period=0.1, horizon=10, control_horizon=5, q=1.0, r=0.1)
#: Attitude MPC, same horizons, sized to the attitude authority (docs/control.md).
ATTITUDE_MPC = MPCSettings(period=0.01, horizon=10, control_horizon=5, q=1.0, q_rate=0.01,
                           r=1e-4, error_bound=1.0, correction_gain=0.05)
#: Attitude PD with the same closed-loop poles as the attitude MPC (ωn ≈ 6 rad/s, ζ ≈ 0.7).
ATTITUDE_PD = PIDGains(kp=36.0, kd=8.3)

FEEDBACK: dict[str, FeedbackLaw] = {
    # the attitude limits follow the rotors' moment authority at the thrust commanded,
    # never narrower than at hover (docs/paper-scenario.md)
    "mpc": CascadeSettings(position=POSITION_MPC, attitude=ATTITUDE_MPC,
                           dynamic_authority=True),
    "pid": CascadeSettings(position=PIDGains(kp=2.5, kd=1.6, ki=0.5), attitude=ATTITUDE_PD),
    # in its boundary layer the sliding mode is the PD ë = −(λ + c) ė − λ c e, c = K/Φ + k_s:
    # both poles (−λ, −c) at 1.5 rad/s, the position PID's time-scale separation below the
    # 6 rad/s attitude loop (c was 6.5 rad/s, on the attitude loop: spectral radius 1.004 at
    # hover); its attitude PD has the attitude MPC's disturbance estimate
    # (docs/paper-scenario.md)
    "smc": CascadeSettings(position=SMCGains(lam=1.5, gain=1.0, boundary=1.0, linear=0.5),
                           attitude=replace(ATTITUDE_PD,
                                            correction_gain=ATTITUDE_MPC.correction_gain)),
    # the MPC cascade with the fixed attitude limits of the hover thrust (mpc until the
    # dynamic authority became its default), for mpc-ilc-fixed
    "mpc-fixed": CascadeSettings(position=POSITION_MPC, attitude=ATTITUDE_MPC),
    # the MPC cascade with the attitude limits at the thrust commanded and a 6-channel
    # feedforward (moments after the attitude loop's limits), for mpc-ilc-moments
    "mpc-moments": CascadeSettings(position=POSITION_MPC, attitude=ATTITUDE_MPC,
                                   dynamic_authority=True, moment_feedforward=True),
    # geometric SE(3) tracking with the PID's position and attitude-PD's gains
    "se3": SE3Settings(kx=2.5, kv=1.6, kr=36.0, kw=8.3),
}


@dataclass(frozen=True)
class LearningPreset:
    feedback: str
    law: Callable[[], LearningLaw]
    safety: SafetySettings
    description: str
    #: identify the vehicle between trials and learn on the identified model
    identification: IdentificationSettings | None = None


LEARNING: dict[str, LearningPreset] = {
    "mpc-ilc": LearningPreset("mpc", lambda: NormOptimalLaw(trust=TrustRegion()),
                              SafetySettings(),
                              "MPC + norm-optimal ILC on the linearized flown closed loop, "
                              "about the vehicle identified from each trial",
                              IdentificationSettings()),
    "mpc-ilc-adaptive": LearningPreset(
        "mpc", lambda: NormOptimalLaw(trust=TrustRegion()), SafetySettings(),
        "mpc-ilc whose feedback is also given the mass identified from each trial",
        IdentificationSettings(feedback=True)),
    # mpc-ilc on the fixed attitude limits: 178 mm every trial at the full feasible torque
    # (docs/paper-scenario.md gives the comparison)
    "mpc-ilc-fixed": LearningPreset(
        "mpc-fixed", lambda: NormOptimalLaw(trust=TrustRegion()), SafetySettings(),
        "mpc-ilc on the MPC cascade with the fixed attitude limits of the hover thrust",
        IdentificationSettings()),
    "mpc-ilc-moments": LearningPreset(
        "mpc-moments",
        lambda: AuthorityMaskedNormOptimalLaw(NormOptimalLaw(trust=TrustRegion())),
        SafetySettings(),
        "mpc-ilc learning the three moments too, where the attitude loop's authority limits",
        IdentificationSettings()),
    "mpc-ilc-kf": LearningPreset(
        "mpc", lambda: NormOptimalLaw(kalman=TrialKalman()), SafetySettings(),
        "mpc-ilc learning from a Kalman estimate of the repeating error across trials"),
    "mpc-ilc-constrained": LearningPreset(
        "mpc", ConstrainedNormOptimalLaw, SafetySettings(),
        "norm-optimal update posed as a QP with learned-input and attitude limits (OSQP)"),
    "mpc-ilc-clipped": LearningPreset(
        "mpc", lambda: ConstrainedNormOptimalLaw(enforce="clip"), SafetySettings(),
        "the constrained law's twin: the same update unconstrained, then clipped"),
    "mpc-ilc-paper": LearningPreset(
        "mpc", lambda: PaperTanhLaw(reading="trial"), SafetySettings(enabled=False),
        "MPC + the paper's tanh law as written (Δ between trials), no safety net"),
    "mpc-ilc-paper-time": LearningPreset(
        "mpc", lambda: PaperTanhLaw(reading="time"), SafetySettings(enabled=False),
        "MPC + the paper's tanh law as written (Δ in time), no safety net"),
    "mpc-ilc-tanh": LearningPreset("mpc", SignSafeTanhLaw, SafetySettings(),
                                   "MPC + sign-safe tanh-scheduled PD-ILC with lead and Q"),
    "mpc-ilc-pd": LearningPreset("mpc", PDLeadLaw, SafetySettings(),
                                 "MPC + PD-ILC with relative-degree lead and Q-filter"),
    "smc-ilc": LearningPreset("smc", SMCILCLaw, SafetySettings(),
                              "sliding-mode control + sliding-mode ILC"),
    "robust-ilc": LearningPreset("pid", RobustInverseLaw, SafetySettings(),
                                 "PID + robust inverse-model ILC (fixed nominal model, β, Q)"),
    "se3-ilc": LearningPreset("se3", NormOptimalLaw, SafetySettings(),
                              "geometric SE(3) tracking + norm-optimal ILC (as mpc-ilc)"),
}

CONTROLLERS = tuple(FEEDBACK) + tuple(LEARNING)


NO_DRAG = (0.0, 0.0, 0.0)


def feedback_settings(name: str, output: str = "moments",
                      drag: tuple[float, float, float] = NO_DRAG) -> FeedbackLaw:
    """The registered feedback law ``name`` emitting ``output`` ("moments", or "rates" /
    "attitude" setpoints for an autopilot), with the vehicle's body-frame linear drag per
    unit mass ``drag`` (1/s) in its model (the cascades only)."""
    law = FEEDBACK[name]
    if tuple(drag) != NO_DRAG:
        if not isinstance(law, CascadeSettings):
            raise ValueError(f"drag: {name!r} has no drag model; the cascades do")
        law = replace(law, drag=(float(drag[0]), float(drag[1]), float(drag[2])))
    if output == "moments":
        return law
    if not isinstance(law, CascadeSettings):
        cascades = ", ".join(n for n, s in FEEDBACK.items() if isinstance(s, CascadeSettings))
        raise ValueError(f"output: {name!r} emits moments only; the cascades ({cascades}) "
                         "also emit 'rates' and 'attitude'")
    # setpoint outputs leave the moments to an inner loop: no moment feedforward there
    return replace(law, output=output, moment_feedforward=False)


def make_controller(name: str, reference: Reference, model: QuadrotorParams,
                    control_period: float = 0.01, duration: float = 20.0,
                    output: str = "moments", drag: tuple[float, float, float] = NO_DRAG,
                    ) -> FeedbackController | LearningController:
    """Build a registered controller for ``reference`` with the vehicle ``model``.

    ``duration`` (s) is the trial length: ``compute`` accepts times in [0, duration), and a
    learning controller learns over it. ``output`` is what ``compute`` returns: the paper's
    input ("moments"), or thrust and body-rate ("rates") or attitude ("attitude") setpoints
    for an autopilot's inner loop (the learner then identifies that loop from its flights).
    ``drag`` is the model's body-frame linear drag per unit mass (d_x, d_y, d_z), 1/s
    (:func:`quadilc.control.controllers.drag_from_vehicle` reads it from a rigid-body
    vehicle description), fed forward by the cascades.
    """
    if name in FEEDBACK:
        return FeedbackController(reference, model, feedback_settings(name, output, drag),
                                  control_period, name, duration)
    if name in LEARNING:
        preset = LEARNING[name]
        fb = FeedbackController(reference, model,
                                feedback_settings(preset.feedback, output, drag),
                                control_period, preset.feedback, duration)
        return LearningController(fb, preset.law(), fb.steps, name, preset.safety,
                                  preset.identification)
    raise ValueError(f"controller: unknown name {name!r}; choose from {', '.join(CONTROLLERS)}")


@dataclass(frozen=True)
class ControllerFactory:
    """A picklable recipe for a registered controller (batch jobs build one per process)."""

    name: str
    reference: Reference
    model: QuadrotorParams
    control_period: float = 0.01
    duration: float = 20.0
    output: str = "moments"
    drag: tuple[float, float, float] = NO_DRAG

    def __call__(self) -> FeedbackController | LearningController:
        return make_controller(self.name, self.reference, self.model, self.control_period,
                               self.duration, self.output, self.drag)
