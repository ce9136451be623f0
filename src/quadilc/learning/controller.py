"""A feedback controller plus a learning law: the composite ``u = u_fb + u_ILC``.

Composition, not inheritance: the learning controller owns a compiled feedback controller
(any :class:`~quadilc.control.controllers.FeedbackController`) and a law. Within a trial it
adds the learned feedforward to the feedback's input (for the cascade, the position loop's
acceleration command) and records what it sees; in ``end_trial()`` it learns. Only the
learning memory (feedforward, best trial, gain scale, the law's memory) crosses trials;
``begin_trial()`` clears the feedback's state only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadilc._validate import positive, positive_int
from quadilc.control.base import (
    COMPUTE_DOC,
    CompiledFlight,
    ControlDiagnostics,
    KernelSpec,
    TrialClock,
    measured_state,
)
from quadilc.control.controllers import FeedbackController
from quadilc.learning import inner_loop, rehearsal
from quadilc.learning.clock import (
    ClockSettings,
    OffsetEstimate,
    estimate_offset,
    schedule,
    shifted,
    shown_disturbance,
    split_step,
)
from quadilc.learning.drag import DragEstimate, DragModelPlant, identify_with_drag
from quadilc.learning.identification import (
    DRIFT_WINDOW,
    IdentificationSettings,
    VehicleEstimate,
    drift_trend,
)
from quadilc.learning.laws import (
    LawMemory,
    LearningLaw,
    LearningStep,
    RehearsableLaw,
    TrialRecord,
)
from quadilc.learning.lifted import LTVModel, linearize_closed_loop
from quadilc.learning.repeatability import Repeatability, split
from quadilc.learning.start import StartSettings, start_correction, start_deviation
from quadilc.plant.dynamics import paper_plant
from quadilc.plant.params import QuadrotorParams


@dataclass(frozen=True)
class SafetySettings:
    """The learning safety monitor.

    Attributes:
        growth_limit: a trial whose 3-D RMSE exceeds ``growth_limit`` × that of the trial
            it is compared with is rejected: the memory rolls back to that trial's and the
            gain is scaled.
        gain_reduction: factor applied to the learning gain at each rollback.
        max_feedforward: bound on each component of the learned acceleration, m/s², for
            the nominal loops; it scales with the feedback's commands (s² for loops made s
            times faster by unbounded actuators, :mod:`quadilc.control.bandwidth`).
        enabled: the monitor's rollback (the bound on the feedforward always applies).
        learn_partial: learn from a trial that ended early (a safety stop) over the part that
            was flown, so the usable horizon grows trial by trial (safe learning).
        compare: "previous": with the last accepted trial; a rollback restores its
            feedforward, and the trial that flies it again is learned from whatever it shows
            (if it is no better, the vehicle changed, not the learning), so a vehicle that
            drifts (a sagging battery) or a lucky trial under gusts or noise does not lock
            learning out (and if it is no better than the rejected trial, the gain the
            rollback halved is given back); "best": with the best trial so far, every trial.
    """

    growth_limit: float = 1.2
    gain_reduction: float = 0.5
    max_feedforward: float = 5.0
    enabled: bool = True
    learn_partial: bool = True
    compare: str = "previous"

    def __post_init__(self) -> None:
        if self.compare not in ("previous", "best"):
            raise ValueError(f"compare: expected 'previous' or 'best', got {self.compare!r}")
        if positive("growth_limit", self.growth_limit) < 1.0:
            raise ValueError(f"growth_limit: must be >= 1, got {self.growth_limit}")
        g = positive("gain_reduction", self.gain_reduction)
        if g >= 1.0:
            raise ValueError(f"gain_reduction: must be < 1, got {g}")
        positive("max_feedforward", self.max_feedforward)


@dataclass(frozen=True)
class LearningEvent:
    trial: int
    rmse: float  # m, 3-D, as measured by the controller
    rolled_back: bool
    gain_scale: float


def _command_scale(feedback: FeedbackController) -> float:
    """The feedback's command scale for its model's actuators (1 unless its settings say:
    :meth:`~quadilc.control.controllers.CascadeSettings.command_scale`)."""
    scale = getattr(feedback.settings, "command_scale", None)
    return 1.0 if scale is None else float(scale(feedback.model, feedback.control_period))


class LearningController:
    """Iterative learning on top of a feedback controller, through the Controller contract.

    Args:
        feedback: the compiled feedback controller (its reference is the one learned).
        law: the learning law.
        steps: trial length N in control periods (learning acts on this fixed grid; the
            feedback controller's own length).
        name: registry name.
        safety: the safety monitor's settings.
        identification: identify the vehicle from each trial and linearize the learning's
            lifted model about it (:mod:`quadilc.learning.identification`); None: about
            the feedback's own model.
        clock: align trials whose repeating disturbance runs on a clock offset from the
            trial's (:mod:`quadilc.learning.clock`); None: the feedforward is read by the
            trial's period index only.
        start: correct each trial's feedforward for the transient its first measured
            state sets (:mod:`quadilc.learning.start`); None: no correction.
    """

    def __init__(self, feedback: FeedbackController, law: LearningLaw, steps: int,
                 name: str = "ilc", safety: SafetySettings | None = None,
                 identification: IdentificationSettings | None = None,
                 clock: ClockSettings | None = None, start: StartSettings | None = None):
        self.feedback = feedback
        #: the vehicle model the controller was built with (the feedback's own model may be
        #: re-identified between trials: ``identification.feedback``)
        self.nominal_model = feedback.model
        self.nominal_tables = feedback.tables  # what a saved memory is fingerprinted by
        self.law = law
        self.name = name
        self.steps = positive_int("steps", steps)
        if self.steps != feedback.steps:
            raise ValueError(f"steps: {steps} periods, but the feedback controller was built "
                             f"for {feedback.steps}")
        self.reference = feedback.reference
        self.control_period = feedback.control_period
        self.feedforward_size = feedback.feedforward_size
        self.safety = safety if safety is not None else SafetySettings()
        self.identification = identification
        #: the vehicle identified from the last trial linearized (None: none yet, or off)
        self.identified: VehicleEstimate | None = None
        #: the body-frame linear drag per unit mass identified with it, 1/s, (3,)
        self.identified_drag = np.zeros(3)
        #: (trial, fitted mass kg) of the last trials learned from, and the drift they
        #: showed as a factor on the feedback's mass
        self._fits: tuple[tuple[float, float], ...] = ()
        self._drift = 1.0
        self._feedforward_bound = self.safety.max_feedforward * _command_scale(feedback)
        #: the learned feedforward (N, F) on the common clock (:mod:`quadilc.learning.clock`;
        #: with the "split" clock memory, the part A every offset reads, on the trial's clock)
        self.feedforward = np.zeros((steps, self.feedforward_size))
        #: the split memory's second part C (N, F): what the feedforward adds per unit σ of
        #: offset (σ = offset / ``clock.max_offset``), on the trial's clock; zeros otherwise
        self.slope = np.zeros((steps, self.feedforward_size))
        self._best_slope = self.slope.copy()  # the slope kept with ``_best``
        self.clock = clock
        #: what the trial being flown reads: the feedforward shifted by the trial's offset
        self._readout = self.feedforward
        #: the disturbance learned trials showed, aligned to the common clock (N, 6) N, the
        #: trials averaged into it, the offsets (periods) of those trials, and the offset
        #: the trial being flown is read with
        self._profile: np.ndarray | None = None
        self._profiled = 0
        self._offsets: list[float] = []
        self._shift = 0.0
        #: the last trial's offset as estimated from the whole trial (None: not estimated)
        self.offset_estimate: OffsetEstimate | None = None
        self.events: list[LearningEvent] = []
        self.last_record: TrialRecord | None = None  # what the last trial looked like
        self.memory = LawMemory()
        self._trial = 0
        self._gain_scale = 1.0
        self._previous: TrialRecord | None = None
        self._constraint_activity: float | None = None
        self._best: tuple[float, np.ndarray] | None = None
        #: the kept trial's squared 3-D error summed instant by instant, (n + 1,) m²: a
        #: trial stopped early is judged against that trial over the instants it flew
        self._best_error: np.ndarray | None = None
        self._retried = False  # the trial being flown retries a rolled-back feedforward
        self._rejected = math.inf  # 3-D RMSE of the trial that rollback rejected, m
        #: the feedback's model that trial flew with (the retry compares like with like
        #: only on the same loop)
        self._rejected_model: QuadrotorParams | None = None
        #: the last trial was worse than the monitor's bound and not rolled back, the
        #: rehearsal having predicted that the memory it would restore flies it no better
        self._excused = False
        #: the last record identified and what it gave (:meth:`_identify`)
        self._identified_from: tuple[TrialRecord, DragEstimate | None] | None = None
        #: the error the last rehearsed step predicted for the trial being flown, (N + 1, 3)
        #: m (None: no prediction to compare with), and the split of the last trial's
        #: error it gave (:mod:`quadilc.learning.repeatability`)
        self._expected: np.ndarray | None = None
        self.repeatability: Repeatability | None = None
        self._diag = ControlDiagnostics()
        self._clock = TrialClock(self.control_period, self.steps)
        self.start = start
        #: the mean and count of the first measured states of the trials flown (the start
        #: the memory learns for), the lifted model of the last update, and the trial's
        #: correction for its own start (N, F; :mod:`quadilc.learning.start`)
        self._start_mean = np.zeros(12)
        self._starts = 0
        self._start_model: LTVModel | None = None
        self._correction = np.zeros((steps, self.feedforward_size))
        self._allocate()

    def _allocate(self) -> None:
        n = self.steps
        self._states = np.full((n, 12), np.nan)
        self._cstates = np.zeros((n, self.feedback.new_state().shape[0]))
        self._commands = np.zeros((n, 4))
        self._seen = np.zeros(n, dtype=bool)
        self._checkpoints: frozenset[int] = frozenset()

    # ---- the Controller contract
    def begin_trial(self) -> None:
        """Start a trial: the feedback's state cleared, the learned feedforward (and any
        start or clock correction) read for this trial; the memory is kept."""
        self.feedback.begin_trial()
        self._clock.begin()
        self._allocate()
        # before the trial shows its offset, the mean of those estimated so far is the best
        # guess (the common clock is the first trial's, itself offset)
        self._shift = float(np.mean(self._offsets)) if self._offsets else 0.0
        self._correction = np.zeros_like(self._correction)
        self._readout = self._read_at(self._shift)
        self._checkpoints = frozenset(self.checkpoints())

    def checkpoints(self) -> tuple[int, ...]:
        """The periods at which the trial being flown re-estimates its clock offset and
        reads the feedforward shifted by it from then on (:meth:`checkpoint`); empty when
        nothing is aligned (alignment off, no profile learned yet, an autopilot's
        setpoints); and period 1, after the first measured state, when the trial corrects
        for its start (:meth:`_correct_start`)."""
        out: set[int] = set()
        if self._correcting_start():
            out.add(1)
        if self.clock is not None and self._profile is not None and not self._setpoints():
            out.update(schedule(self.clock, self.control_period, self.steps))
        return tuple(sorted(out))

    def checkpoint(self, k: int, flight: CompiledFlight, feedforward: np.ndarray) -> None:
        """After the first ``k`` periods of a compiled trial (``flight``): estimate the
        trial's offset from them and write the feedforward read out from period ``k`` on
        into ``feedforward`` (N, F), the array the compiled loop reads."""
        self._states[:k] = flight.measurements[:k]
        self._commands[:k] = flight.commands[:k]
        self._realign(k)
        feedforward[k:] = self._readout[k:]

    def _realign(self, k: int) -> None:
        """Re-estimate the offset from periods 0 .. k − 1 and read from period k on with it;
        at period 1, correct for the trial's start."""
        if k == 1 and self._correcting_start():
            self._correct_start()
        est = self._offset_of(k)
        if est.confident and est.shift != self._shift:
            self._shift = est.shift
            readout = self._readout.copy()  # the periods flown keep what they read
            lim = self._feedforward_bound
            readout[k:] = np.clip(self._read_at(est.shift)[k:] + self._correction[k:],
                                  -lim, lim)
            self._readout = readout

    def _correcting_start(self) -> bool:
        """The trial corrects for its start (``start``): after ``start.after`` trials,
        with a lifted model of the loop to predict the transient by."""
        return (self.start is not None and self._start_model is not None
                and self._starts >= self.start.after and not self._setpoints()
                and self._start_model.steps == self.steps)

    def _correct_start(self) -> None:
        """The feedforward from period 1 on corrected for the transient the trial's first
        measured state sets, against the mean start of the trials flown so far
        (:mod:`quadilc.learning.start`); nothing when it started there exactly."""
        assert self._start_model is not None
        first = self._states[0]
        deviation = np.zeros(self._start_model.a.shape[1])
        deviation[:12] = start_deviation(first, self._start_mean)
        if not np.all(np.isfinite(deviation)) or not np.any(deviation):
            return
        law = self.law
        correction = start_correction(self._start_model, deviation,
                                      getattr(law, "regularization", 1e-6),
                                      getattr(law, "smoothness", 1e-2))
        lim = self._feedforward_bound
        readout = self._readout.copy()
        readout[1:] = np.clip(readout[1:] + correction[1:], -lim, lim)
        self._correction = readout - self._readout
        self._readout = readout

    def _split(self) -> bool:
        """The feedforward is kept in two parts, A + σ C (``ClockSettings.memory``)."""
        return self.clock is not None and self.clock.memory == "split"

    def _sigma(self, shift: float) -> float:
        """An offset of ``shift`` periods in units of the largest searched (σ of the split
        memory)."""
        assert self.clock is not None
        return shift * self.control_period / self.clock.max_offset

    def _read_at(self, shift: float) -> np.ndarray:
        """The feedforward (N, F) a trial offset by ``shift`` periods reads: the memory
        shifted, or with the split memory A + σ C (bounded); the memory itself at 0."""
        if not shift:
            return self.feedforward
        return self._read_memory(self.feedforward, self.slope, shift)

    def _read_memory(self, feedforward: np.ndarray, slope: np.ndarray, shift: float
                     ) -> np.ndarray:
        """What the memory ``feedforward`` (N, F; with the split memory its ``slope``, N, F)
        reads at an offset of ``shift`` periods (a new array)."""
        if not self._split():
            return shifted(feedforward, shift)
        lim = self._feedforward_bound
        return np.clip(feedforward + self._learned_sigma(shift) * slope, -lim, lim)

    def _learned_sigma(self, shift: float) -> float:
        """σ of an offset of ``shift`` periods, clipped to the range of the offsets the
        split memory has seen (0 before any): C is the slope of a least-squares line
        through them, and read beyond them it would be extrapolated (``trial-variation``'s
        third trial, 57 ms off after 0 and −13 ms, would read C four times as far as any
        offset had told it); at the nearest end of the range the memory holds what it
        learned there."""
        sigma = self._sigma(shift)
        if not self._offsets:
            return 0.0
        lo, hi = min(self._offsets), max(self._offsets)
        return min(max(sigma, self._sigma(lo)), self._sigma(hi))

    def _offset_of(self, k: int) -> OffsetEstimate:
        """The offset shown by the first ``k`` periods against the learned profile."""
        if self.clock is None or self._profile is None or k < 3:
            return OffsetEstimate.none()
        states = self._states[:k]
        if not np.all(np.isfinite(states)):
            return OffsetEstimate.none()
        shown, wrench = shown_disturbance(states, self._commands[:k], self.feedback.model,
                                          self.control_period)
        lags = int(math.ceil(self.clock.max_offset / self.control_period))
        return estimate_offset(shown, self._profile, lags, self.clock, wrench)

    def _learn_clock(self, record: TrialRecord) -> float:
        """The whole trial's offset (periods, 0 when none counts); the trial's disturbance,
        aligned by it, averaged into the profile."""
        if self.clock is None or self._setpoints() or record.steps < self.steps:
            return 0.0
        shown, wrench = shown_disturbance(record.states, record.commands, self.feedback.model,
                                          self.control_period)
        shown = np.vstack([shown, shown[-1:]])  # (N, 6): the last period repeats
        wrench = np.vstack([wrench, wrench[-1:]])
        if self._profile is None:  # the first trial learned sets the common clock
            self._profile, self._profiled = shown, 1
            self.offset_estimate = OffsetEstimate(0.0, True, 1.0, 0.0)
            self._offsets.append(0.0)
            return 0.0
        lags = int(math.ceil(self.clock.max_offset / self.control_period))
        est = self.offset_estimate = estimate_offset(shown, self._profile, lags, self.clock,
                                                     wrench)
        # the disturbance at the trial's period k is the profile's at k + shift; what the
        # thrust's drift showed is not the disturbance
        self._profiled += 1
        shown = shown - est.nuisance * wrench
        self._profile += (shifted(shown, -est.shift) - self._profile) / self._profiled
        self._offsets.append(est.shift)
        return est.shift

    def compute(self, t: float, state: np.ndarray) -> np.ndarray:
        meas = measured_state(state)  # first: a call refused for it keeps its period
        k = self._clock.period(t)
        self._states[k] = meas
        self._cstates[k] = self.feedback.state
        self._seen[k] = True
        if k in self._checkpoints:
            self._realign(k)
        u = self.feedback.compute_with_feedforward(t, meas, self._readout[k])
        self._commands[k] = u
        return u

    def end_trial(self) -> None:
        """Close the trial and learn from it: the vehicle identified, the next trial's
        feedforward updated (or the memory rolled back by the safety monitor); a trial
        with gaps, or too short, is not learned from. ``events[-1]`` says what was done."""
        self._clock.end()
        self.feedback.end_trial()
        # the trial's counts, read now: re-modelling the feedback below rebuilds it empty
        flown_diag = self.feedback.diagnostics
        flown_memory = self.feedforward.copy()
        record, gap = self._record()
        self.offset_estimate = None
        # the trial's offset from the whole trial, before anything is learned from it
        seen = len(self._offsets)  # trials on the common clock before this one
        shift = self._learn_clock(record) if record is not None else 0.0
        self.last_record = record
        if record is not None and np.all(np.isfinite(record.states[0])):
            self._starts += 1
            self._start_mean += start_deviation(record.states[0], self._start_mean) / self._starts
        trial = self._trial
        rolled_back = False
        expected, self._expected = self._expected, None  # a prediction serves one trial
        if record is None:
            # a trial with gaps in what was measured says nothing about the memory: it is
            # neither learned from nor rolled back; one stopped before it could be learned
            # from (a safety stop) is the memory's failure
            rolled_back = False if gap else self._roll_back()
            rmse = float("inf")
            self._excused = False
        else:
            rmse = record.rmse
            best = self._best
            retried = self._retried
            self._retried = False
            if retried and (self._rejected <= self.safety.growth_limit * self._allowed(rmse)
                            or (self._rejected_model is not None
                                and self.feedback.model != self._rejected_model)):
                # the restored feedforward does not do clearly better than the rejected one
                # (judged against it by the monitor's own rule, the rejected trial would
                # have passed), or it flew another loop (the feedback followed the drift
                # since: the retry cannot tell the step's fault from the loop's change):
                # the step is not shown to have made that trial worse (the vehicle
                # changed, or what does not repeat did), so the gain it cost is given back
                self._gain_scale = min(1.0, self._gain_scale / self.safety.gain_reduction)
            worse = (self.safety.enabled and best is not None and not retried
                     and rmse > self.safety.growth_limit * self._allowed(self._best_over(record)))
            # the rehearsal may excuse one trial, not two in a row: where its model is what
            # is wrong, the step it excused is caught on the next trial
            excused, self._excused = self._excused, False
            if worse and not excused and not self._restoring_helps(record, shift):
                self._excused, worse = True, False
            if worse:
                rolled_back = self._roll_back()
                if rolled_back and self.safety.compare == "previous":
                    # the restored feedforward is flown once and that trial is learned from
                    # whatever it shows: if it is no better, the vehicle changed (a battery
                    # sagging), not the learning, and rolling back again would only stop
                    # learning for good (as would one lucky trial under gusts or noise)
                    self._retried = True
                    self._rejected = rmse
                    self._rejected_model = self.feedback.model
                # the vehicle drifted while it flew
                self._follow_drift(trial, record.steps, record)
                if self._remodel(record):  # what the vehicle is holds, rejected or not
                    self.memory = LawMemory()
                    self._previous = None
            elif self._remodel(record):
                # the loop changed: learning starts afresh on it from the next trial
                self._keep_best(record)
                self.memory = LawMemory()
                self._previous = None
            else:
                flown = record.steps
                if flown == self.steps and (best is None or rmse < best[0]
                                            or self.safety.compare == "previous"):
                    self._keep_best(record)
                step = LearningStep(trial, self._gain_scale, self._previous, self.memory,
                                    self.linearize)
                lim = self._feedforward_bound
                rehearsed = None
                if flown == self.steps:
                    fraction = 1.0
                    if expected is not None and expected.shape == record.error.shape:
                        self.repeatability = split(record.error, expected)
                        fraction = self.repeatability.step_fraction
                    rehearsed = self._rehearsed(record, step, fraction)
                if rehearsed is not None:
                    proposed, memory = rehearsed
                    activity = None
                else:
                    update = self.law.update(self._readout[:flown], record, step)
                    proposed = np.clip(update.feedforward, -lim, lim)
                    memory, activity = update.memory, update.constraint_activity
                if self._split():
                    # the step the law wants at this trial's offset, shared between A and
                    # C by what the offsets seen so far tell apart (clock.split_step); the
                    # read-out at this offset then moves by the whole step
                    change = proposed - self._readout[:flown]
                    sigmas = np.array([self._sigma(v) for v in self._offsets[:seen]])
                    w_a, w_c = split_step(sigmas, self._sigma(shift))
                    self.feedforward[:flown] = np.clip(self.feedforward[:flown] + w_a * change,
                                                       -lim, lim)
                    self.slope[:flown] += w_c * change
                elif shift or self._readout is not self.feedforward:
                    # learned on the trial's clock, kept on the common one: only the step
                    # is moved there (the memory read and written back through two
                    # interpolations every trial would be low-passed trial after trial)
                    change = np.zeros_like(self.feedforward)
                    change[:flown] = proposed - self._readout[:flown]
                    self.feedforward = np.clip(self.feedforward + shifted(change, -shift),
                                               -lim, lim)
                else:
                    self.feedforward[:flown] = proposed
                self.memory = memory
                self._follow_drift(trial, flown)
                if activity is not None:
                    self._constraint_activity = activity
                self._previous = record
        self._trial = trial + 1
        self.events.append(LearningEvent(trial, rmse, rolled_back, self._gain_scale))
        est, rep = self.memory.estimate, self.repeatability
        repeating = (est.rms if est is not None
                     else rep.repeating_rms if rep is not None else None)
        change = (float(np.sqrt(np.mean((self.feedforward - flown_memory) ** 2)))
                  if self.feedforward.shape == flown_memory.shape else None)
        self._diag = replace(flown_diag, rolled_back=rolled_back,
                             learning_gain=self._gain_scale,
                             repeating_error=repeating,
                             constraint_activity=self._constraint_activity,
                             learning_step=change)

    @property
    def diagnostics(self) -> ControlDiagnostics:
        """The feedback's counts of the trial, with the learning's (rollback, gain, constraint
        activity) after ``end_trial``."""
        return self._diag if self._diag.steps else self.feedback.diagnostics

    @property
    def trials_done(self) -> int:
        """Trials learned from so far (including those of a loaded memory)."""
        return self._trial

    # ---- the compiled loop
    def kernel_spec(self) -> KernelSpec:
        spec = self.feedback.kernel_spec()
        # a copy when shifted: checkpoint() rewrites what is read from then on
        return spec._replace(feedforward=self._readout.copy() if self._checkpoints
                             else self._readout)

    def absorb(self, flight: CompiledFlight) -> None:
        k = flight.flags.shape[0]
        self._states[:k] = flight.measurements
        self._cstates[:k] = flight.controller_states
        self._commands[:k] = flight.commands
        self._seen[:k] = True
        self.feedback.absorb(flight)

    # ---- persistence (quadilc.learning.memory)
    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the learning memory with its provenance to ``path`` (``.npz``)."""
        from quadilc.learning import memory

        return memory.save(self, path, overwrite)

    def load(self, path: str | Path) -> dict[str, Any]:
        """Continue from a memory saved by :meth:`save` on the same flight; its provenance.

        A memory learned with another reference, law, model, period or trial length is
        refused with a ValueError naming what differs.
        """
        from quadilc.learning import memory

        return memory.load(self, path)

    # ---- learning internals
    def linearize(self, record: TrialRecord) -> LTVModel:
        """The lifted model of the feedback's closed loop along ``record``.

        A feedback controller commanding an autopilot's setpoints is linearized with the
        inner loop identified from ``record`` (:mod:`quadilc.learning.inner_loop`); one
        commanding moments, with ``identification`` set, about the vehicle identified from
        ``record`` (:mod:`quadilc.learning.identification`). Kept to correct the next
        trial's start by, when ``start`` is set.
        """
        model = self._linearized(record)
        if self.start is not None:
            self._start_model = model
        return model

    def _linearized(self, record: TrialRecord) -> LTVModel:
        plant: object = None
        mode = getattr(self.feedback.bundle, "output", 0)
        if not mode and self.identification is not None:
            model = self.feedback.model
            found = self._refresh_identified(record)
            if found is not None:
                paper = paper_plant(replace(found.vehicle.params(model),
                                            motor_time_constant=0.0))
                plant = DragModelPlant(paper, found.drag) if np.any(found.drag) else paper
        elif mode:
            model = replace(self.feedback.model, motor_time_constant=0.0)
            # the vehicle's drag, as flown, is part of the loop the learning steps through
            drag = inner_loop.identify_drag(record.states, record.commands, model.mass,
                                            model.gravity, self.control_period)
            plant = inner_loop.identify_model(record.states, record.commands, mode,
                                              self.control_period, paper_plant(model), drag)
            if plant.rotor_lag > 0.0:  # the rotor forces become states of the lifted model
                return inner_loop.linearize_lagged(self.feedback, record.states,
                                                   record.controller_states,
                                                   record.feedforward, record.commands, plant)
        return linearize_closed_loop(self.feedback, record.states, record.controller_states,
                                     record.feedforward, plant=plant)

    def _rehearsed(self, record: TrialRecord, step: LearningStep, fraction: float = 1.0
                   ) -> tuple[np.ndarray, LawMemory] | None:
        """The law's step, found on the trial rehearsed on the identified vehicle, with the
        law's memory after it; None where the rehearsal does not apply (a law that hands no
        terms for its step, :class:`~quadilc.learning.laws.RehearsableLaw`; an autopilot's
        setpoints; no identification) or failed to stay finite: the law's own step on the
        lifted model is then taken.

        A norm-optimal law with a trust-region step proposes its step from the lifted model,
        which is linear about the flown trial. Its step is instead iterated
        to the optimum on the rehearsed nonlinear loop (:mod:`quadilc.learning.rehearsal`:
        the feedback flown offline against the identified vehicle with the disturbance the
        trial showed): Gauss-Newton, each iteration the law's norm-optimal step on the
        rehearsal linearized, halved until the rehearsed error falls. The law's step size
        (its trust region and the safety monitor's scale) then takes that fraction of the
        way to the rehearsed optimum, and the trust region is told what the rehearsal
        predicts for it, so its ratio measures how well the rehearsal predicts the vehicle.
        The step taken is at most ``fraction`` of the way, the share of the error that
        repeats (:attr:`~quadilc.learning.repeatability.Repeatability.step_fraction`, from
        how the last prediction missed this trial); the error predicted for the next trial
        is kept to measure that share again. The law's own step is not computed, nor the
        flown loop linearized for it, unless a start correction or a law keeping its model
        needs that model: half of the update's cost on the paper's preset went to a
        proposal the rehearsal replaced.
        """
        ident, law = self.identification, self.law
        if (ident is None or ident.rehearsal == 0 or self._setpoints()
                or not isinstance(law, RehearsableLaw)):
            return None
        terms = law.rehearsal_terms(record, step)
        if terms is None:
            return None
        self._refresh_identified(record)
        kept_model = None
        if self.start is not None or terms.keeps_model:
            # the model the law keeps, or the flown loop's, which corrects the next start
            kept_model = step.memory.model if terms.keeps_model else None
            kept_model = self.linearize(record) if kept_model is None else kept_model
        memory = LawMemory(kept_model, step.memory.estimate, terms.state)
        model = self.feedback.model
        params = replace(self.identified.params(model) if self.identified is not None
                         else model, motor_time_constant=0.0)
        n = record.steps
        flown_ff = record.feedforward
        target = self.feedback.tables.position[:n + 1]
        disturbance = rehearsal.disturbance_estimate(record.states, record.commands, params,
                                                     self.control_period)
        start = (record.states[0], record.controller_states[0])

        def rehearse(ff: np.ndarray) -> tuple[np.ndarray, rehearsal.Rehearsed] | None:
            r = rehearsal.fly(self.feedback, params, start, ff, disturbance)
            return (target - r.states[:, :3], r) if r.finite else None

        base = rehearse(flown_ff)
        if base is None:
            return None
        # what the replay misses (lag, inertia, the force's hold over a period), taken as
        # independent of the feedforward
        offset = record.error - base[0]
        lim = self._feedforward_bound
        plant = paper_plant(params)

        def linearize(flight: rehearsal.Rehearsed, ff: np.ndarray) -> LTVModel:
            return linearize_closed_loop(self.feedback, flight.states[:n],
                                         flight.controller_states, ff, plant=plant)

        # a damped search fits the rehearsed trial harder: where most of its error does not
        # repeat (gusts, noise), that is the last trial's realization it fits (on the circle
        # under gusts and noise it took trial 5 from 81 to 481 mm), so it is for a model
        # that fails where the error mostly repeats (the step fraction C / (C + ν) > 1/2)
        found = rehearsal.gauss_newton(
            rehearse, linearize, (terms.regularization, terms.smoothness),
            (flown_ff.copy(), base, float(np.sum(record.error ** 2))),
            offset, lim, ident.rehearsal, ident.worthwhile, damp=fraction > 0.5)
        ff, cost, moved = found.feedforward, found.cost, found.moved
        err = found.attempt[0]
        gain = step.gain_scale * (1.0 if step.previous is None else terms.state.gain)
        # what does not repeat is not worth learning: a step beyond the repeating share
        # makes the next trial worse in expectation (learning/repeatability.py)
        gain = min(gain, fraction)
        if not moved or gain <= 0.0:
            # nothing worth a trial: the feedforward is kept (the same error is expected
            # again), and the next step starts from the trust region's initial size
            self._expected = record.error.copy()
            return flown_ff.copy(), replace(memory, step=None)
        if gain < 1.0:
            ff = np.clip(flown_ff + gain * (ff - flown_ff), -lim, lim)
            got = rehearse(ff)
            if got is None:
                return None
            err, cost = got[0], float(np.sum((got[0] + offset) ** 2))
        self._expected = err + offset
        return ff, replace(memory, step=replace(terms.state, predicted=cost))

    def _refresh_identified(self, record: TrialRecord) -> DragEstimate | None:
        """The vehicle identified from ``record``, kept as what the learning models now
        (``identified``, ``identified_drag``); None, keeping the last, where it failed."""
        # mass and drag together: a mass fitted alone absorbs the drag (+19 % on the
        # lemniscate with the paper vehicle's rotor drag; learning/drag.py)
        found = self._identify(record)
        if found is not None:
            self.identified, self.identified_drag = found.vehicle, found.drag
        return found

    def _identify(self, record: TrialRecord) -> DragEstimate | None:
        """The vehicle (mass, inertias, drag) identified from ``record``, once per record:
        the rehearsal, the rollback's check, the drift follower and the re-modelling all
        read the same trial."""
        assert self.identification is not None
        if self._identified_from is None or self._identified_from[0] is not record:
            found = identify_with_drag(record.states, record.commands, self.nominal_model,
                                       self.control_period, self.identification)
            self._identified_from = (record, found)
        return self._identified_from[1]

    def _restoring_helps(self, record: TrialRecord, shift: float) -> bool:
        """Whether the memory a rollback would restore (read at this trial's offset of
        ``shift`` periods) is predicted to fly this trial better than the memory flown: both
        rehearsed on the trial (the vehicle identified from ``record``, the disturbance it
        showed; :mod:`quadilc.learning.rehearsal`), the replay's miss of the flown trial
        added to each. True where no rehearsal applies (another law, an autopilot's
        setpoints, no identification, a partial trial) or it failed to stay finite.

        A trial can be worse than the last without any fault of the step: the vehicle
        sagged since, the disturbance ran on a clock the memory has not learned, the start
        scattered. The restored memory then flies it no better, and rolling back only loses
        the step (``trial-variation``: trial 3, 23 mm after 9.5, rolled back; the restored
        memory flew 26.7 mm on the next). The replay's own miss is no test of the model
        here (the disturbance is what explains the flown trial, 0.05 mm on
        ``trial-variation``), so the caller lets the rehearsal excuse one trial, not two
        in a row.
        """
        ident = self.identification
        if (ident is None or ident.rehearsal == 0 or self._setpoints() or self._best is None
                or record.steps < self.steps):
            return True
        found = self._identify(record)
        if found is None:
            return True
        params = replace(found.vehicle.params(self.feedback.model), motor_time_constant=0.0)
        target = self.feedback.tables.position[:record.steps + 1]
        disturbance = rehearsal.disturbance_estimate(record.states, record.commands, params,
                                                     self.control_period)
        start = (record.states[0], record.controller_states[0])

        def rehearsed(ff: np.ndarray) -> np.ndarray | None:
            r = rehearsal.fly(self.feedback, params, start, ff, disturbance)
            return target - r.states[:, :3] if r.finite else None

        flown = rehearsed(record.feedforward)
        # restored, the trial would have been corrected for its start alike
        restored = rehearsed(self._read_memory(self._best[1], self._best_slope, shift)
                             + self._correction[:record.steps])
        if flown is None or restored is None:
            return True
        miss = record.error - flown  # what the replay misses, taken as the same for both
        predicted = float(np.sqrt(np.mean(np.sum((restored + miss) ** 2, axis=1))))
        return predicted < record.rmse

    def _allowed(self, compared: float) -> float:
        """The RMSE (m) the safety monitor scales by its growth limit: the trial compared
        with, plus (in quadrature) the part of the error that does not repeat as the last
        split measured it (:mod:`quadilc.learning.repeatability`), when the monitor
        compares with the previous trial.

        Two trials that differ in what does not repeat (noise, gusts, a scattered start, a
        disturbance on another clock) differ in RMSE by that part even when the step did
        nothing: a frozen feedforward on ``trial-variation`` scatters 3-16 mm over offsets,
        and judged by RMSE alone every trial at an unfavourable offset was rolled back, its
        step lost. The allowance is measured before this trial (from the last prediction's
        miss), so a step that hurts cannot widen its own bound; without a measurement, or
        where the prediction is exact (``paper.toml``), it is 0.
        """
        rep = self.repeatability
        if rep is None or self.safety.compare != "previous":
            return compared
        return math.hypot(compared, rep.nonrepeating_rms)

    def _follow_drift(self, trial: int, flown: int, record: TrialRecord | None = None
                      ) -> None:
        """Re-model the feedback by how the vehicle drifts (``identification.follow_drift``).

        The loop the feedforward is learned in is kept while the vehicle drifts (a battery
        that sags): the feedback's mass is scaled by the fitted mass's trend, and a thrust
        scale and a mass scale cancel in its inversion, so the drifted vehicle with the
        re-modelled feedback is the loop the feedforward was learned in. The trend is the
        least-squares line through the last fitted masses, counted when its slope is
        significant against the line's own residuals
        (:func:`~quadilc.learning.identification.drift_trend`: the fit's scatter from trial
        to trial under gusts and noise, ±2.5 % on ``realistic``, is ten times its standard
        error within a trial, which alone read noise as drift). The feedback's mass is set
        for the next trial's vehicle: the first trend found also covers the trials its
        window spans (the vehicle drifted while the trend was not yet significant), and
        each later one moves it by the line's change since the trial it was last set for.
        A trial rolled back (``record``) is fitted too: the vehicle drifted while it flew.
        A trial stopped early (``flown`` < N periods) is not: it flew another part of
        the path under another part of the repeating disturbance, and its fit is not the
        same measurement as a whole trial's (``safe-learning``: trials stopped in a 2 N gust
        burst fitted 0.894 kg, the whole trials after them 0.845 kg, on a vehicle that never
        changed; read as a 7 % sag, the re-modelled loop flew 70 mm after 2.05).
        The vehicle's offset from the model is left to the learning: re-modelling it
        changes the loop (the attitude authority follows the hover thrust,
        ``mpc-ilc-adaptive``).
        """
        ident, est = self.identification, self.identified
        if (ident is None or not ident.follow_drift or ident.feedback or self._setpoints()
                or flown < self.steps):
            return
        if record is not None:
            found = self._identify(record)
            est = None if found is None else found.vehicle
        if est is None or not np.isfinite(est.fitted_mass):
            return
        self._fits = (*self._fits, (float(trial), est.fitted_mass))[-DRIFT_WINDOW:]
        trend = drift_trend(self._fits, est.mass_std * est.fitted_mass)
        if trend is None:
            return
        # a drift of exactly 1 has never been followed: the first trend covers its window
        since = self._fits[0][0] if self._drift == 1.0 else self._fits[-2][0] + 1.0
        self._drift *= trend.change(since, trial + 1.0)
        # re-modelled every trial the trend counts, without the identification's hysteresis
        # (the trend test is this follower's filter): a 1 %/trial sag against the 1 %
        # hysteresis re-modelled every other trial. A rotor-force scale (what the fitted
        # mass's trend reads) scales the moments, thrust differences, as the thrust: the
        # effective roll and pitch inertias drift with the mass (followed by the mass
        # alone, ``trial-variation``'s drift alone crept from 0.9 mm at trial 8 to 3.5 at
        # trial 20; with them, to 1.0). Yaw is kept, as the identification keeps it.
        nominal, d = self.nominal_model, self._drift
        self.set_feedback_model(replace(self.feedback.model, mass=nominal.mass * d,
                                        Ix=nominal.Ix * d, Iy=nominal.Iy * d))

    def _remodel(self, record: TrialRecord) -> bool:
        """Give the feedback the mass identified from ``record`` (``identification.
        feedback``) and roll and pitch inertias; True when that changed one of them by more
        than ``identification.relearn``."""
        ident = self.identification
        if ident is None or not ident.feedback or self._setpoints():
            return False
        found = self._identify(record)
        current = self.feedback.model
        if found is None:
            return False
        est = self.identified = found.vehicle
        fitted = est.params(current)
        # a parameter moves only when it moved by more than the hysteresis from the
        # feedback's current value (the fit's scatter does not rebuild it every trial)
        moved = {k: getattr(fitted, k) for k in ("mass", "Ix", "Iy")
                 if abs(getattr(fitted, k) / getattr(current, k) - 1.0) > ident.hysteresis}
        if not moved:
            return False
        self.set_feedback_model(replace(current, **moved))
        return max(abs(v / getattr(current, k) - 1.0) for k, v in moved.items()) > ident.relearn

    def set_feedback_model(self, model: QuadrotorParams) -> None:
        """Rebuild the feedback controller on ``model`` (its reference, settings, grid kept)."""
        fb = self.feedback
        self.feedback = FeedbackController(fb.reference, model, fb.settings,
                                           fb.control_period, fb.name,
                                           fb.steps * fb.control_period)
        self._feedforward_bound = self.safety.max_feedforward * _command_scale(self.feedback)

    def _setpoints(self) -> bool:
        """The feedback commands an autopilot's setpoints (not the paper's inputs)."""
        return bool(getattr(self.feedback.bundle, "output", 0))

    def _keep_best(self, record: TrialRecord) -> None:
        """Keep the memory just flown (feedforward and split slope) as the one a rollback
        restores, with its trial's RMSE (m) and squared error instant by instant."""
        self._best = (record.rmse, self.feedforward.copy())
        self._best_error = np.cumsum(np.sum(record.error ** 2, axis=1))
        self._best_slope = self.slope.copy()

    def _best_over(self, record: TrialRecord) -> float:
        """The kept trial's 3-D RMSE (m) over the instants ``record`` flew: its own RMSE for
        a trial as long as it (or without its errors: a memory saved before they were
        kept), else over the first instants only. A trial stopped early (a safety stop, or
        a user ending the trial) is compared over the same part of the path: its start is
        typically the worst part of a flight, and against the whole trial's RMSE a step
        that flew that part better was rolled back."""
        assert self._best is not None
        rows = record.error.shape[0]
        kept = self._best_error
        if kept is None or rows >= kept.shape[0]:
            return self._best[0]
        return math.sqrt(float(kept[rows - 1]) / rows)

    def _roll_back(self) -> bool:
        if not self.safety.enabled or self._best is None:
            return False
        self.feedforward = self._best[1].copy()
        self.slope = self._best_slope.copy()
        self._gain_scale *= self.safety.gain_reduction
        self.memory = replace(self.memory, model=None)
        return True

    def _record(self) -> tuple[TrialRecord | None, bool]:
        """The trial as the controller saw it: every period, or the first n of them when
        the trial was stopped early and ``learn_partial`` is set; else None. And whether
        it is None for a gap in what was measured (a skipped period in the middle, more
        than a tenth of the samples not finite) rather than for stopping early.

        Samples whose measurement was not finite (a sensor dropout) are interpolated from
        their neighbours; a trial missing more than a tenth of them is not learned from.
        """
        n = int(np.argmin(self._seen)) if not np.all(self._seen) else self.steps
        if np.any(self._seen[n:]):
            return None, True
        if n < 10 or (n < self.steps and not self.safety.learn_partial):
            return None, False
        states = self._states[:n]
        bad = ~np.all(np.isfinite(states), axis=1)
        if bad.mean() > 0.1:
            return None, True
        if bad.any():
            good = np.flatnonzero(~bad)
            for j in range(12):
                states[bad, j] = np.interp(np.flatnonzero(bad), good, states[good, j])
        tables = self.feedback.tables
        err = np.empty((n + 1, 3))
        rate = np.empty((n + 1, 3))
        err[:n] = tables.position[:n] - states[:, :3]
        rate[:n] = tables.velocity[:n] - states[:, 6:9]
        err[n], rate[n] = err[n - 1], rate[n - 1]
        return TrialRecord(states=states.copy(), controller_states=self._cstates[:n].copy(),
                           feedforward=self._readout[:n].copy(), error=err, error_rate=rate,
                           control_period=self.control_period,
                           commands=self._commands[:n].copy()), False


LearningController.compute.__doc__ = COMPUTE_DOC
