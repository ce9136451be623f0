"""Learning laws: how the feedforward of the next trial is made from the last one.

Every law maps ``(f_j, trial record, step) → update``, with ``f`` the feedforward (N, 3),
for the cascade an acceleration in m/s² (world x, y, z) added to the position loop's
command, and the tracking error ``e = reference − measured`` (m) and its rate (m/s) read
from the record. The :class:`LearningStep` carries what crosses trials besides the
feedforward (the previous record, the safety monitor's gain scale, the law's own memory) and
how to linearize the flown closed loop; the law returns its next memory and its figures in a
:class:`LawUpdate` instead of mutating anything. Each law also gives its lifted form
(:meth:`lifted`) for the convergence analysis (:mod:`quadilc.learning.analysis`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from quadilc._validate import finite, nonnegative, positive
from quadilc.learning import maps
from quadilc.learning.filters import QFilter, lead
from quadilc.learning.lifted import LTVModel, norm_optimal_step


@dataclass(frozen=True)
class TrialRecord:
    """What a learning controller saw during one trial (N control periods).

    Attributes:
        states: measured 12-state before each step, (N, 12).
        controller_states: the feedback controller's state before each step, (N, C).
        feedforward: feedforward applied, (N, 3), m/s².
        error: reference − measured position at instants 0..N, (N + 1, 3), m (the last
            instant is not measured by the controller and repeats instant N − 1).
        error_rate: reference − measured velocity, (N + 1, 3), m/s.
        control_period: s.
        commands: what the feedback controller commanded at each step, (N, 4).
    """

    states: np.ndarray
    controller_states: np.ndarray
    feedforward: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    control_period: float
    commands: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @property
    def steps(self) -> int:
        """Control periods flown (N, or fewer after a safety stop)."""
        return int(self.states.shape[0])

    @property
    def rmse(self) -> float:
        """3-D root-mean-square position error, m."""
        return float(np.sqrt(np.mean(np.sum(self.error ** 2, axis=1))))


@dataclass(frozen=True)
class TrialEstimate:
    """A Kalman filter's estimate of the repeating error, carried from trial to trial.

    Attributes:
        error: estimated repeating part of the error at instants 0..N, (N + 1, 3), m.
        variance: its variance per sample, m² (the same for every sample and axis).
        predicted_change: what the last update is predicted to change it by, (N + 1, 3), m.
        gain: the Kalman gain of the last correction (1 at the first trial).
    """

    error: np.ndarray
    variance: float
    predicted_change: np.ndarray
    gain: float = 1.0

    @property
    def rms(self) -> float:
        """3-D RMS of the estimated repeating error, m."""
        return float(np.sqrt(np.mean(np.sum(self.error ** 2, axis=1))))


@dataclass(frozen=True)
class TrialKalman:
    """Kalman filter across trials of the repeating part of the error, sample by sample.

    The repeating error evolves from trial to trial by the change the learning update is
    predicted to make (from the lifted model) plus a random walk of variance
    ``process_noise`` (m²: how the repeating disturbance drifts between trials); each trial
    measures it with noise of variance ``measurement_noise`` (m²: gusts, sensor noise, what
    does not repeat). Learning from the estimate instead of the last raw error averages the
    non-repeating part out (the gain falls like 1/j until the drift balances it).

    The defaults state priors, not a tuning: a repeating error that drifts by about 1 mm
    between trials and a non-repeating one of about 3 cm RMS. (Estimating the noise from the
    innovations was tried: the linearization's own error inflates it and learning stalls.)
    """

    process_noise: float = 1e-6
    measurement_noise: float = 1e-3

    def __post_init__(self) -> None:
        positive("process_noise", self.process_noise)
        positive("measurement_noise", self.measurement_noise)

    def correct(self, state: TrialEstimate | None, error: np.ndarray) -> TrialEstimate:
        """The estimate after seeing a trial's ``error`` (N + 1, 3)."""
        if state is None or state.error.shape != error.shape:
            return TrialEstimate(error.copy(), self.measurement_noise, np.zeros_like(error))
        prior = state.error - state.predicted_change
        var = state.variance + self.process_noise
        gain = var / (var + self.measurement_noise)
        return TrialEstimate(prior + gain * (error - prior), (1 - gain) * var,
                             np.zeros_like(error), gain)


@dataclass(frozen=True)
class LawMemory:
    """What a law carries from one update to the next (besides the feedforward).

    Attributes:
        model: the lifted model a law identified and keeps (None: none yet, or dropped after
            a rollback).
        estimate: a cross-trial filter's estimate of the repeating error.
        step: a trust-region law's step state (None: none yet).
    """

    model: LTVModel | None = None
    estimate: TrialEstimate | None = None
    step: StepState | None = None


@dataclass(frozen=True)
class StepState:
    """What a trust-region step size carries to the next update.

    Attributes:
        gain: the fraction of the norm-optimal step taken at the last update.
        before: Σ‖e‖² of the trial that update learned from, m².
        predicted: Σ‖e − P Δ‖² the lifted model predicted for the next trial, m².
    """

    gain: float
    before: float
    predicted: float


@dataclass(frozen=True)
class TrustRegion:
    """The learning step sized by how well the lifted model predicted the last one.

    After each trial the achieved reduction of Σ‖e‖² is compared with the one the lifted
    model predicted for the step taken (ρ = achieved / predicted, the trust-region ratio).
    ρ ≥ ``good``: the model is trusted and the step grows by ``grow`` (up to 1, the full
    norm-optimal step); ρ < ``poor``: it shrinks by ``shrink`` (down to ``floor``). Both
    failures of the model shrink the step: a wrong model (the vehicle differs from the
    one linearized, the step left its linear range) and an error that does not repeat
    (gusts, noise, a scattered start): a step cannot remove what does not repeat, so near
    the non-repeating floor the achieved reduction falls behind the predicted one and the
    step shrinks, averaging what does not repeat over trials instead of learning each
    trial's realization of it. ``floor`` keeps learning alive for what drifts.
    """

    initial: float = 0.5
    grow: float = 1.5
    shrink: float = 0.5
    good: float = 0.75
    poor: float = 0.5
    floor: float = 0.25

    def __post_init__(self) -> None:
        for name in ("initial", "shrink", "floor"):
            v = positive(name, getattr(self, name))
            if v > 1.0:
                raise ValueError(f"{name}: must be in (0, 1], got {v}")
        if positive("grow", self.grow) < 1.0:
            raise ValueError(f"grow: must be >= 1, got {self.grow}")
        if not 0.0 <= finite("poor", self.poor) < finite("good", self.good) <= 1.0:
            raise ValueError(f"poor, good: expected 0 <= poor < good <= 1, got "
                             f"{self.poor}, {self.good}")

    def ratio(self, state: StepState, achieved: float) -> float:
        """ρ: reduction achieved over reduction predicted (Σ‖e‖², m²)."""
        predicted = state.before - state.predicted
        if predicted <= 0.0:
            return 0.0
        return (state.before - achieved) / predicted

    def next_gain(self, state: StepState | None, achieved: float) -> float:
        """The step for the next update after a trial with Σ‖e‖² = ``achieved``."""
        if state is None:
            return self.initial
        rho = self.ratio(state, achieved)
        gain = state.gain
        if rho >= self.good:
            gain = min(1.0, gain * self.grow)
        elif rho < self.poor:
            gain = max(self.floor, gain * self.shrink)
        return gain


@dataclass(frozen=True)
class LearningStep:
    """What a law may read at one update besides the feedforward and the trial record.

    Attributes:
        trial: index of the trial just flown (0-based).
        gain_scale: the safety monitor's scale on the learning step (1 until a rollback).
        previous: the record of the last trial learned from (None at the first update).
        memory: the law's memory from its previous update.
        linearize: the lifted model of the closed loop along a record (the flown loop
            linearized, :func:`quadilc.learning.lifted.linearize_closed_loop`).
    """

    trial: int
    gain_scale: float
    previous: TrialRecord | None
    memory: LawMemory
    linearize: Callable[[TrialRecord], LTVModel]

    @classmethod
    def first(cls, linearize: Callable[[TrialRecord], LTVModel] | None = None) -> LearningStep:
        """The step of a first update (no memory), e.g. to try a law on a record alone."""
        return cls(0, 1.0, None, LawMemory(), linearize or _no_model)


def _no_model(record: TrialRecord) -> LTVModel:
    raise ValueError("linearize: no closed loop was given to linearize")


@dataclass(frozen=True)
class LawUpdate:
    """A law's result: the next feedforward (N, F), its memory and per-update figures."""

    feedforward: np.ndarray
    memory: LawMemory
    constraint_activity: float | None = None


class LearningLaw(Protocol):
    @property
    def name(self) -> str: ...

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        """The next trial's feedforward from this one's."""
        ...

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """The law on a window as ``Q (u + L_e e + L_v ė)`` with ``pos``, ``vel`` (3w × 3w)
        the lifted model it learns on (:mod:`quadilc.learning.analysis`)."""
        ...


@dataclass(frozen=True)
class RehearsalTerms:
    """What a law hands a caller that finds its norm-optimal step on another model than the
    flown loop's (the controller's rehearsal on the identified vehicle,
    :mod:`quadilc.learning.rehearsal`), instead of computing the step itself.

    Attributes:
        state: the trust region's state after learning from the record; its ``gain`` is the
            fraction of the step to take, its ``predicted`` left at ``before`` for the caller
            to set from its own prediction.
        regularization, smoothness: the weights of the norm-optimal step (as the law's).
        keeps_model: whether the law keeps the lifted model of its first trial (the caller
            then carries it in the memory it returns) rather than relinearizing every trial.
    """

    state: StepState
    regularization: float
    smoothness: float
    keeps_model: bool


@runtime_checkable
class RehearsableLaw(Protocol):
    """A law whose step a caller may compute on another model (:class:`RehearsalTerms`)."""

    def rehearsal_terms(self, record: TrialRecord, step: LearningStep
                        ) -> RehearsalTerms | None:
        """The terms of this update's step, or None where the law's step is not a trusted
        norm-optimal step a caller could find elsewhere."""
        ...


def _filtered(q: QFilter | None, signal: np.ndarray, dt: float) -> np.ndarray:
    return signal if q is None else q.apply(signal, dt)


def _led_errors(record: TrialRecord, lead_time: float) -> tuple[np.ndarray, np.ndarray]:
    """Error and error rate ``lead_time`` s ahead, at instants 0..N−1: (N, 3) each."""
    n = int(round(lead_time / record.control_period))
    return lead(record.error, n)[:-1], lead(record.error_rate, n)[:-1]


def _same_length(previous: TrialRecord | None, record: TrialRecord) -> TrialRecord | None:
    """The previous trial if it covers the same horizon (after a safety stop it may not)."""
    return previous if previous is not None and previous.steps == record.steps else None


def _mu_tanh(mu: float, x: np.ndarray) -> np.ndarray:
    return mu * np.tanh(x)


@dataclass(frozen=True)
class PaperTanhLaw:
    """The paper's law, literally: ``u⁺ = u + kp tanh(Δe) e + kd tanh(Δė) ė``, tanh scaled by μ.

    ``reading`` chooses what Δ means, which the paper leaves open: "trial" (the change from
    the previous trial; the first update uses Δe = e) or "time" (the change from the
    previous sample). Either way the gain can change sign, so the law can unlearn: it is
    kept as written and reported as it behaves.
    """

    kp: float = 0.1
    kd: float = 10.0
    mu: float = 1.0
    reading: Literal["trial", "time"] = "trial"
    name: str = "paper-tanh"

    def __post_init__(self) -> None:
        finite("kp", self.kp)
        finite("kd", self.kd)
        finite("mu", self.mu)
        if self.reading not in ("trial", "time"):
            raise ValueError(f"reading: expected 'trial' or 'time', got {self.reading!r}")

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        e, ed = record.error[:-1], record.error_rate[:-1]
        if self.reading == "trial":
            prev = _same_length(step.previous, record)
            de = e - prev.error[:-1] if prev is not None else e
            ded = ed - prev.error_rate[:-1] if prev is not None else ed
        else:
            de = np.diff(e, axis=0, prepend=e[:1])
            ded = np.diff(ed, axis=0, prepend=ed[:1])
        change = self.kp * _mu_tanh(self.mu, de) * e + self.kd * _mu_tanh(self.mu, ded) * ed
        return LawUpdate(ff + step.gain_scale * change, step.memory)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """At the first update (Δe = e of the recorded trial), where the gains are frozen.

        Like the update, each input is corrected by its own sample's error: no lead."""
        w = pos.shape[1] // 3
        e = record.error[1:w + 1]
        ed = record.error_rate[1:w + 1]
        if self.reading == "trial":
            de, ded = e, ed
        else:
            de = np.diff(record.error[:w + 1], axis=0)
            ded = np.diff(record.error_rate[:w + 1], axis=0)
        s = maps.shift(w, 0)
        le = s @ np.diag(self.kp * self.mu * np.tanh(de).reshape(-1))
        lv = s @ np.diag(self.kd * self.mu * np.tanh(ded).reshape(-1))
        return maps.pd_law(w, le, lv, None, record.control_period,
                           "gains frozen at the first update; they change sign")


@dataclass(frozen=True)
class SignSafeTanhLaw:
    """The paper's tanh idea with a gain that cannot change sign.

    ``u⁺ = Q[u + kp (1 + μ tanh|Δe|) e(k+λ) + kd (1 + μ tanh|Δė|) ė(k+λ)]``: the gain grows
    with the size of the change (the paper's "accelerate convergence") but stays in
    [k, (1 + μ) k], with a relative-degree lead λ and a zero-phase Q-filter.
    """

    kp: float = 0.5
    kd: float = 0.5
    mu: float = 1.0
    lead_time: float = 0.4
    qfilter: QFilter | None = field(default_factory=lambda: QFilter(0.5))
    name: str = "sign-safe-tanh"

    def __post_init__(self) -> None:
        nonnegative("kp", self.kp)
        nonnegative("kd", self.kd)
        nonnegative("mu", self.mu)
        nonnegative("lead_time", self.lead_time)

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        e, ed = _led_errors(record, self.lead_time)
        de, ded = e, ed
        prev = _same_length(step.previous, record)
        if prev is not None:
            pe, ped = _led_errors(prev, self.lead_time)
            de, ded = e - pe, ed - ped
        change = (self.kp * (1 + _mu_tanh(self.mu, np.abs(de))) * e
                  + self.kd * (1 + _mu_tanh(self.mu, np.abs(ded))) * ed)
        return LawUpdate(_filtered(self.qfilter, ff + step.gain_scale * change,
                                   record.control_period), step.memory)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """At the first update (Δe = e of the recorded trial), where the gains are frozen.

        Like the update, each input is corrected by its own sample's error: no lead."""
        w = pos.shape[1] // 3
        dt = record.control_period
        s = maps.shift(w, int(round(self.lead_time / dt)))
        e = record.error[1:w + 1].reshape(-1)
        ed = record.error_rate[1:w + 1].reshape(-1)
        le = s @ np.diag(self.kp * (1 + self.mu * np.tanh(np.abs(e))))
        lv = s @ np.diag(self.kd * (1 + self.mu * np.tanh(np.abs(ed))))
        return maps.pd_law(w, le, lv, self.qfilter, dt, "gains frozen at the first update")


@dataclass(frozen=True)
class PDLeadLaw:
    """PD-type ILC with a relative-degree lead and a zero-phase Q-filter.

    ``u⁺(k) = Q[u(k) + kp e(k+λ) + kd ė(k+λ)]``; kp in 1/s², kd in 1/s, lead λ in s.
    """

    kp: float = 0.5
    kd: float = 0.5
    lead_time: float = 0.4
    qfilter: QFilter | None = field(default_factory=lambda: QFilter(0.5))
    name: str = "pd-lead"

    def __post_init__(self) -> None:
        nonnegative("kp", self.kp)
        nonnegative("kd", self.kd)
        nonnegative("lead_time", self.lead_time)

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        e, ed = _led_errors(record, self.lead_time)
        return LawUpdate(_filtered(self.qfilter, ff + step.gain_scale * (self.kp * e
                                                                         + self.kd * ed),
                                   record.control_period), step.memory)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        w = pos.shape[1] // 3
        dt = record.control_period
        s = maps.shift(w, int(round(self.lead_time / dt)))
        return maps.pd_law(w, self.kp * s, self.kd * s, self.qfilter, dt)


@dataclass(frozen=True)
class NormOptimalLaw:
    """Norm-optimal ILC on the lifted model of the closed loop actually flown.

    ``Δ = argmin ‖e − P Δ‖² + λ‖Δ‖²``, i.e. ``(PᵀP + λI) Δ = Pᵀe``, solved by a Riccati
    recursion on the time-varying linearization of controller + controller's plant model
    along the last trial (:mod:`quadilc.learning.lifted`). ``relinearize`` rebuilds the
    model every trial (it follows the trajectory as it converges); otherwise the model of
    the first trial is kept.

    With ``kalman``, the update learns from a cross-trial Kalman estimate of the repeating
    error (:class:`TrialKalman`) instead of the last trial's raw error.

    With ``trust``, the later steps are sized by how well the lifted model predicted the
    last one (:class:`TrustRegion`) instead of the fixed ``later_gain``.

    The first update takes the full step: trial 1's error is almost all repeatable. Later
    updates take ``later_gain`` of it, which averages what does not repeat (gusts, noise)
    over trials instead of learning the last trial's realization of it (a full step doubles
    the variance of the non-repeating error), and still removes what the linearization
    missed geometrically.
    """

    regularization: float = 1e-6
    smoothness: float = 5e-3
    later_gain: float = 0.5
    relinearize: bool = True
    qfilter: QFilter | None = None
    kalman: TrialKalman | None = None
    trust: TrustRegion | None = None
    name: str = "norm-optimal"

    def __post_init__(self) -> None:
        positive("regularization", self.regularization)
        positive("smoothness", self.smoothness)
        g = positive("later_gain", self.later_gain)
        if g > 1.0:
            raise ValueError(f"later_gain: must be in (0, 1], got {g}")

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        model = step.memory.model
        if model is None or self.relinearize:
            model = step.linearize(record)
        target = record.error
        gain = 1.0 if step.previous is None else self.later_gain
        estimate = step.memory.estimate
        if self.kalman is not None:
            # learn from the filtered repeating error; the filter does the averaging that
            # the reduced later step does otherwise, so every step is a full one
            estimate = self.kalman.correct(estimate, record.error)
            target, gain = estimate.error, 1.0
        trusted = self.trust is not None and self.kalman is None
        if trusted:
            gain = self._trusted_gain(record, step)
        delta = step.gain_scale * gain * norm_optimal_step(
            model, target, self.regularization, self.smoothness)
        state = step.memory.step
        if estimate is not None or trusted:
            change = model.apply(delta)
            if estimate is not None:
                estimate = replace(estimate, predicted_change=change)
            if trusted:
                state = self._state(record, step, gain,
                                    float(np.sum((record.error - change) ** 2)))
        return LawUpdate(_filtered(self.qfilter, ff + delta, record.control_period),
                         LawMemory(model, estimate, state))

    def rehearsal_terms(self, record: TrialRecord, step: LearningStep
                        ) -> RehearsalTerms | None:
        """The terms of this update's step for a caller that computes it (the controller's
        rehearsal iterates it on the nonlinear loop); None without a trust region, with the
        Kalman filter (its step learns from an estimate, not the record) or with a Q-filter
        (the filtered step is not the norm-optimal optimum a caller would find). Neither
        linearizes nor steps."""
        if self.trust is None or self.kalman is not None or self.qfilter is not None:
            return None
        state = self._state(record, step, self._trusted_gain(record, step))
        return RehearsalTerms(state, self.regularization, self.smoothness,
                              keeps_model=not self.relinearize)

    def _trusted_gain(self, record: TrialRecord, step: LearningStep) -> float:
        assert self.trust is not None
        if step.previous is None:
            return 1.0
        prev = step.memory.step
        if prev is not None and prev.before > 0 and step.previous.steps == record.steps:
            return self.trust.next_gain(prev, float(np.sum(record.error ** 2)))
        return self.trust.initial if prev is None else prev.gain

    def _state(self, record: TrialRecord, step: LearningStep, gain: float,
               predicted: float | None = None) -> StepState:
        """The trust region's state after a step of ``gain``; ``predicted`` Σ‖e − PΔ‖²
        (default: the trial's own Σ‖e‖², for a caller that predicts it elsewhere)."""
        assert self.trust is not None
        # the first update's full step is not where later ones start: ``initial``
        ref = gain if step.previous is not None else self.trust.initial
        achieved = float(np.sum(record.error ** 2))
        return StepState(ref, achieved, achieved if predicted is None else predicted)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        """Exactly; ``later`` uses the step of updates after the first (``later_gain``)."""
        lmat = maps.norm_optimal_matrix(pos, self.regularization, self.smoothness)
        gain = self.later_gain if later else 1.0
        w = pos.shape[1] // 3
        q = maps.qfilter_matrix(self.qfilter, w, record.control_period)
        return maps.LiftedLaw(q, gain * lmat, np.zeros_like(lmat))


@dataclass(frozen=True)
class SMCILCLaw:
    """Sliding-mode ILC: ``u_ff⁺(k) = Q[u_ff(k) + Γ s(k + λ_t)]``, ``s = ė + λ e``.

    Γ in 1/s (s is a velocity), λ in 1/s, lead λ_t in s. The textbook lead is one sample;
    with the attitude loop's lag between the feedforward and the position that diverges on
    x for every Γ tried, so the lead and the Q-filter are tuned like the PD-type laws'
    (same budget: a grid over Γ, λ, lead and cutoff on two references; docs/paper-fidelity.md).
    """

    gamma: float = 2.0
    lam: float = 1.5
    lead_time: float = 0.4
    qfilter: QFilter | None = field(default_factory=lambda: QFilter(0.5))
    name: str = "smc-ilc"

    def __post_init__(self) -> None:
        positive("gamma", self.gamma)
        positive("lam", self.lam)
        nonnegative("lead_time", self.lead_time)

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        e, ed = _led_errors(record, self.lead_time)
        change = self.gamma * (ed + self.lam * e)
        return LawUpdate(_filtered(self.qfilter, ff + step.gain_scale * change,
                                   record.control_period), step.memory)

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        w = pos.shape[1] // 3
        dt = record.control_period
        s = maps.shift(w, int(round(self.lead_time / dt)))
        return maps.pd_law(w, self.gamma * self.lam * s, self.gamma * s, self.qfilter, dt)


@dataclass(frozen=True)
class RobustInverseLaw:
    """Robust inverse-model ILC: ``u⁺ = Q[u + β P̂⁻¹ e]`` with a fixed nominal model P̂.

    P̂ is the lifted model of the closed loop identified once, on the first trial, with the
    controller's nominal plant; its regularized inverse is applied by the same Riccati
    solver. 0 < β < 1 and the Q-filter buy robustness to the model error (chosen for a
    ±20 % mass uncertainty: β = 0.5 keeps |1 − β P/P̂| < 1 for P/P̂ in [0.8, 1.2] with margin).
    """

    beta: float = 0.5
    regularization: float = 1e-6
    smoothness: float = 1e-2
    qfilter: QFilter | None = field(default_factory=lambda: QFilter(3.0))
    name: str = "robust-inverse"

    def __post_init__(self) -> None:
        b = finite("beta", self.beta)
        if not 0.0 < b < 1.0:
            raise ValueError(f"beta: must be in (0, 1), got {b}")
        positive("regularization", self.regularization)
        positive("smoothness", self.smoothness)

    def update(self, ff: np.ndarray, record: TrialRecord, step: LearningStep) -> LawUpdate:
        model = step.memory.model
        if model is None or model.steps != record.steps:
            model = step.linearize(record)
        delta = norm_optimal_step(model, record.error, self.regularization, self.smoothness)
        return LawUpdate(_filtered(self.qfilter, ff + step.gain_scale * self.beta * delta,
                                   record.control_period), replace(step.memory, model=model))

    def lifted(self, pos: np.ndarray, vel: np.ndarray, record: TrialRecord,
               later: bool = False) -> maps.LiftedLaw:
        lmat = maps.norm_optimal_matrix(pos, self.regularization, self.smoothness)
        w = pos.shape[1] // 3
        q = maps.qfilter_matrix(self.qfilter, w, record.control_period)
        return maps.LiftedLaw(q, self.beta * lmat, np.zeros_like(lmat))
