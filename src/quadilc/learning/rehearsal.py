"""A trial rehearsed on the identified model: the feedback's closed loop flown offline.

The lifted model (:mod:`quadilc.learning.lifted`) is linear about the last trial: a large
step (the first ones on a vehicle that differs from its model) leaves its linear range, the
tilt limit, the acceleration clips and the rotor limits act where they did not before, and
the step's prediction fails (on the 20 % lighter vehicle the first full step was predicted
to bring 161 mm to 3.5 mm and gave 80 mm). Here the compiled feedback controller is flown
against the identified vehicle (:mod:`quadilc.learning.identification`) offline, with the
disturbance the last trial showed replayed as forces and moments, so a candidate
feedforward is judged on the nonlinear loop before a trial is spent on it:

- :func:`disturbance_estimate`: the forces and moments (N, 6; N, N·m, the paper model's
  ``d``) that the measured motion needs beyond what the commanded input applies (rotor
  limits included), per control period. Measured states and the controller's own commands
  are all it reads: what a controller on a vehicle has.
- :func:`fly`: the closed loop of the feedback and that model with a given feedforward,
  from the trial's initial state; its states and controller states along the way.
- :func:`gauss_newton`: the norm-optimal step iterated on rehearsals (each candidate
  flown offline, halved until the rehearsed error falls), with what it cost
  (linearizations, rehearsals flown).

What the replay misses (an unmodelled lag, inertia, the hold of the force over a period) is
the difference between the flown trial and its rehearsal with the flown feedforward; the
learning adds it to every rehearsal as a fixed output correction (an error that does not
depend on the feedforward, to first order).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass, replace

import numba
import numpy as np

from quadilc.control.base import controller_step
from quadilc.learning.lifted import LTVModel, NormOptimalSolver
from quadilc.plant.dynamics import paper_plant
from quadilc.plant.integrators import plant_period
from quadilc.plant.mixer import clip_rotor_forces, forces_from_input
from quadilc.plant.params import QuadrotorParams


@dataclass(frozen=True)
class Rehearsed:
    """A rehearsal of one trial.

    Attributes:
        states: 12-state at instants 0..n, (n + 1, 12) (n: periods flown before a state
            stopped being finite, else N).
        controller_states: the feedback's state before each period, (n, C).
        finite: every period was flown with a finite state.
    """

    states: np.ndarray
    controller_states: np.ndarray
    finite: bool


@numba.njit(cache=True, nogil=True)
def _applied(commands, k_yaw, f_min, f_max, out):  # type: ignore[no-untyped-def]
    """The paper input the rotors apply for each commanded one (rotor limits), (N, 4)."""
    f = np.empty(4)
    for k in range(commands.shape[0]):
        c = commands[k]
        forces_from_input(c[0], c[1], c[2], c[3], k_yaw, f)
        clip_rotor_forces(f, f_min, f_max)
        out[k, 0] = f[0] + f[1] + f[2] + f[3]
        out[k, 1] = f[3] - f[1]
        out[k, 2] = f[2] - f[0]
        out[k, 3] = k_yaw * (f[3] + f[1] - f[0] - f[2])


def disturbance_estimate(states: np.ndarray, commands: np.ndarray, params: QuadrotorParams,
                         control_period: float) -> np.ndarray:
    """The paper model's disturbance ``d`` (N, 6) that explains the measured motion.

    Args:
        states: measured 12-state before each period, (N, 12).
        commands: commanded paper input at each period, (N, 4).
        params: the vehicle as identified (mass, inertias, rotor limits).
        control_period: T, s.

    Per period, ``d = u1 r3 − m (Δv / T + g e3)`` (world frame, N) and
    ``d_i = gyroscopic + l u_i − I_i Δω_i / T`` (N·m), the signs of
    :func:`~quadilc.plant.dynamics.state_derivative`; r3 and the rates at the period's
    middle. The last period repeats the one before.
    """
    x = np.asarray(states, dtype=float)
    n = x.shape[0]
    u = np.empty((n, 4))
    _applied(np.ascontiguousarray(commands[:n], dtype=float), params.yaw_moment_coefficient,
             params.min_rotor_thrust, params.max_rotor_thrust, u)
    d = np.zeros((n, 6))
    if n < 2:
        return d
    m, g, dt = params.mass, params.gravity, control_period
    ang = 0.5 * (x[1:, 3:6] + x[:-1, 3:6])
    phi, theta, psi = ang[:, 0], ang[:, 1], ang[:, 2]
    r3 = np.stack([np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                   np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi),
                   np.cos(phi) * np.cos(theta)], axis=1)
    acc = (x[1:, 6:9] - x[:-1, 6:9]) / dt
    acc[:, 2] += g
    d[:-1, :3] = u[:-1, :1] * r3 - m * acc
    w = 0.5 * (x[1:, 9:12] + x[:-1, 9:12])
    alpha = (x[1:, 9:12] - x[:-1, 9:12]) / dt
    ix, iy, iz, arm = params.Ix, params.Iy, params.Iz, params.arm_length
    d[:-1, 3] = (iy - iz) * w[:, 1] * w[:, 2] + arm * u[:-1, 1] - ix * alpha[:, 0]
    d[:-1, 4] = (iz - ix) * w[:, 0] * w[:, 2] + arm * u[:-1, 2] - iy * alpha[:, 1]
    d[:-1, 5] = (ix - iy) * w[:, 0] * w[:, 1] + u[:-1, 3] - iz * alpha[:, 2]
    d[-1] = d[-2]
    return d


@numba.njit(cache=True, nogil=True)
def _fly(ctrl, plant, start, inputs, period, out):  # type: ignore[no-untyped-def]
    """Fly ``ctrl`` against ``plant`` from ``start`` = (12-state, controller state) with
    ``inputs`` = (feedforward (N, F), disturbance (N, 6)) and ``period`` = (rotor ceiling N,
    RK4 step s, steps per period); ``out`` = (states (N + 1, 12), controller states (N, C)).
    Returns the periods flown with a finite state."""
    x0, cs0 = start
    ff, dist = inputs
    ceiling, dt, n_sub = period
    states_out, cs_out = out
    n = ff.shape[0]
    x = x0.copy()
    cs = cs0.copy()
    meas = np.empty(12)
    u = np.empty(4)
    act = np.zeros(4)
    d_half = np.empty((2 * n_sub + 1, 6))
    eff = np.ones(4)
    for i in range(12):
        states_out[0, i] = x[i]
    for k in range(n):
        for i in range(cs.shape[0]):
            cs_out[k, i] = cs[i]
        for i in range(12):
            meas[i] = x[i]
        controller_step(ctrl, k, meas, cs, ff[k], u)
        for s in range(2 * n_sub + 1):
            for i in range(6):
                d_half[s, i] = dist[k, i]
        plant_period(plant, x, act, u, d_half, dt, n_sub, ceiling, eff)
        for i in range(12):
            if not np.isfinite(x[i]):
                return k
            states_out[k + 1, i] = x[i]
    return n


@dataclass(frozen=True)
class _Flown:
    """A rehearsal kept with everything it was flown from (``fly``'s arguments)."""

    bundle: object
    params: QuadrotorParams
    start: tuple[np.ndarray, np.ndarray]
    inputs: tuple[np.ndarray, np.ndarray]
    substeps: int
    rehearsed: Rehearsed

    def flies(self, bundle: object, params: QuadrotorParams, start: tuple[np.ndarray, ...],
              inputs: tuple[np.ndarray, ...], substeps: int) -> bool:
        return (bundle is self.bundle and params == self.params and substeps == self.substeps
                and all(a.shape == b.shape and np.array_equal(a, b)
                        for a, b in zip((*start, *inputs), (*self.start, *self.inputs),
                                        strict=True)))


#: Rehearsals kept per feedback controller: a base flight and a Gauss-Newton search's
#: three candidates, which a converged trial flies again exactly.
_KEPT = 4
_FLOWN: weakref.WeakKeyDictionary[object, list[_Flown]] = weakref.WeakKeyDictionary()


def fly(feedback, params: QuadrotorParams, start: tuple[np.ndarray, np.ndarray],  # type: ignore[no-untyped-def]
        feedforward: np.ndarray, disturbance: np.ndarray, plant_substeps: int = 10
        ) -> Rehearsed:
    """The feedback's closed loop with the paper model of ``params`` (no motor lag).

    Args:
        feedback: compiled feedback controller (``bundle``, ``control_period``,
            :class:`~quadilc.control.controllers.FeedbackController`).
        params: the model vehicle.
        start: (12-state, controller state) at instant 0.
        feedforward: (N, F), the learned input per period.
        disturbance: (N, 6), the paper model's ``d`` per period (N, N·m).
        plant_substeps: RK4 steps per control period.

    The flight is a deterministic function of these, so one flown from exactly the same
    ones as a recent one (the same controller object, bit for bit: a converged trial
    rehearses its feedforward and its search's candidates again) is that one, returned
    without flying (its arrays are read-only).
    """
    model = replace(params, motor_time_constant=0.0)
    ff = np.ascontiguousarray(feedforward, dtype=float)
    n = ff.shape[0]
    begin = (np.array(start[0], dtype=float), np.array(start[1], dtype=float))
    inputs = (ff, np.ascontiguousarray(disturbance[:n], dtype=float))
    try:
        kept = _FLOWN.setdefault(feedback, [])
    except TypeError:  # not weakly referable or not hashable: nothing is kept
        kept = []
    for i, old in enumerate(kept):
        if old.flies(feedback.bundle, model, begin, inputs, plant_substeps):
            kept.insert(0, kept.pop(i))
            return old.rehearsed
    states = np.full((n + 1, 12), np.nan)
    cstates = np.zeros((n, begin[1].shape[0]))
    flown = _fly(feedback.bundle, paper_plant(model), begin, inputs,
                 (float(model.max_rotor_thrust), feedback.control_period / plant_substeps,
                  plant_substeps), (states, cstates))
    states, cstates = states[:flown + 1], cstates[:flown]
    states.flags.writeable = cstates.flags.writeable = False
    done = Rehearsed(states, cstates, flown == n)
    kept.insert(0, _Flown(feedback.bundle, model, begin, (ff.copy(), inputs[1].copy()),
                          plant_substeps, done))
    del kept[_KEPT:]
    return done


#: A rehearsal's error (reference − position, (N + 1, 3) m) and the rehearsal itself.
Attempt = tuple[np.ndarray, Rehearsed]


@dataclass(frozen=True)
class GaussNewton:
    """The outcome of :func:`gauss_newton`.

    Attributes:
        feedforward: the last accepted feedforward (N, F) (the start's if none was).
        attempt: its rehearsal's error and rehearsal.
        cost: Σ‖e + offset‖² of it, m².
        moved: some step was accepted.
        linearizations: lifted models linearized and factored; flights: rehearsals
            flown.
    """

    feedforward: np.ndarray
    attempt: Attempt
    cost: float
    moved: bool
    linearizations: int
    flights: int


#: The regularization's multipliers, in turn, for a step whose model promised a gain the
#: rehearsal did not show (Levenberg-Marquardt damping; see :func:`gauss_newton`).
DAMPING = (1e2, 1e4, 1e6)


def gauss_newton(rehearse: Callable[[np.ndarray], Attempt | None],
                 linearize: Callable[[Rehearsed, np.ndarray], LTVModel],
                 weights: tuple[float, float], start: tuple[np.ndarray, Attempt, float],
                 offset: np.ndarray, bound: float, iterations: int, worthwhile: float,
                 damp: bool = True) -> GaussNewton:
    """Up to ``iterations`` norm-optimal steps on the rehearsed loop, each on the last
    accepted rehearsal linearized afresh.

    Args:
        rehearse: the rehearsal of a feedforward (N, F): its error and flight, or None if
            it did not stay finite.
        linearize: the lifted model of the rehearsal ``flight`` with feedforward ``ff``.
        weights: the norm-optimal step's (regularization, smoothness)
            (:class:`~quadilc.learning.lifted.NormOptimalSolver`).
        start: (feedforward, its rehearsal, its cost Σ‖e + offset‖² m²).
        offset: what the replay misses, added to every rehearsal's error, (N + 1, 3) m.
        bound: the feedforward's bound (its units), applied to every candidate.
        iterations: Gauss-Newton iterations at most.
        worthwhile: a step is accepted when it lowers the cost by this fraction.
        damp: whether a step the model promised and the rehearsal denied is damped (below).

    Each step is tried whole, halved and quartered. When none is accepted although the
    lifted model predicted the whole step to gain the worthwhile fraction, the model is
    what failed, not the optimum that was reached: the step is solved again on the same
    linearization with the regularization multiplied by each of :data:`DAMPING` in turn
    and tried whole (Levenberg-Marquardt: a damped step is shorter and turns towards the
    gradient, which a model right to first order gets right), and an iteration that
    needed damping starts the next one a level lower. When no step is accepted the search
    ends. (A model kept between iterations, re-linearized only when its whole step failed,
    took the 20 % lighter vehicle to 4.8 mm instead of 3.9 mm: docs/architecture.md.)
    """
    ff, attempt, cost = start
    regularization, smoothness = weights
    moved = False
    flights = 0
    schedule = (1.0, *DAMPING) if damp else (1.0,)  # the regularization's multipliers
    first = 0  # where the search along the schedule starts: a level below the last success
    for it in range(iterations):
        model = linearize(attempt[1], ff)
        error = attempt[0] + offset
        accepted = None
        for level in range(first, len(schedule)):
            if level == 0:
                # the undamped solver is kept with the model (a model kept between trials
                # brings its factorization); a damped one is not: one per level would add
                # 370 MB a level at 200k samples
                delta = NormOptimalSolver.factor(model, regularization, smoothness).step(error)
                alphas: tuple[float, ...] = (1.0, 0.5, 0.25)
            elif first == 0 and level == 1 and not _promised(model, delta, error, cost,
                                                              worthwhile):
                break  # nothing worth it was predicted: an optimum, not a failed model
            else:
                delta = _damped_step(model, regularization * schedule[level], smoothness,
                                     error)
                alphas = (1.0,)
            for alpha in alphas:
                cand = np.clip(ff + alpha * delta, -bound, bound)
                got = rehearse(cand)
                flights += 1
                if got is not None and float(np.sum((got[0] + offset) ** 2)) < (
                        1.0 - worthwhile) * cost:
                    accepted = (cand, got)
                    break
            if accepted is not None:
                first = max(0, level - 1)
                break
        if accepted is None:
            return GaussNewton(ff, attempt, cost, moved, it + 1, flights)
        ff, attempt = accepted
        cost, moved = float(np.sum((attempt[0] + offset) ** 2)), True
    return GaussNewton(ff, attempt, cost, moved, iterations, flights)


def _damped_step(model: LTVModel, regularization: float, smoothness: float,
                 error: np.ndarray) -> np.ndarray:
    """The norm-optimal step for ``error`` at a damped ``regularization``, its factorization
    dropped after it (not kept with the model)."""
    solver = NormOptimalSolver.factor(model, regularization, smoothness)
    del model.factored[(solver.regularization, solver.smoothness)]
    return solver.step(error)


def _promised(model: LTVModel, delta: np.ndarray, error: np.ndarray, cost: float,
              worthwhile: float) -> bool:
    """Whether ``model`` predicts the step ``delta`` (N, F) to take ``error`` (N + 1, 3) m,
    whose cost is ``cost`` = Σ‖error‖² m², down by the worthwhile fraction."""
    predicted = error - model.apply(delta)
    return float(np.sum(predicted ** 2)) < (1.0 - worthwhile) * cost
