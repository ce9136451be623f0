"""Linearized loops at hover: the controller and the plant apart, margins and bandwidths.

A compiled feedback controller and the plant it flies are linearized *separately* around a
hover, by central finite differences through the same kernels every trial flies:

- the plant over one control period, :func:`~quadilc.plant.integrators.advance` (state: the
  plant's own state and its actuator state, e.g. rotor forces; input: the paper's
  ``u = [u1 u2 u3 u4]``; output: the 12-state a perfect sensor reads);
- the controller's step, :func:`~quadilc.control.base.step_controller` (state: its carried
  state entries; inputs: the measured 12-state, an offset of the reference's position and
  yaw at the current period, and the feedforward; output: ``u``).

Both are discrete-time state-space models at the control period T (:class:`StateSpace`).
Composed they give the closed loop; broken at one plant input channel with the other three
closed they give the loop transfer ``L_i(e^{jωT})`` whose gain, phase, delay and disk margins
:func:`loop_margins` computes. The closed loop from the reference gives the position and yaw
bandwidths; the attitude loop with the position loop opened gives the roll and pitch ones.
Every definition is in docs/review-figures.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from quadilc._validate import positive, positive_int, vector
from quadilc.control.base import step_controller
from quadilc.control.controllers import CascadeSettings, FeedbackController
from quadilc.control.loop_laws import PIDGains
from quadilc.control.se3 import SE3Settings
from quadilc.plant.integrators import STATE_SIZES, advance, observe, plant_kernel
from quadilc.plant.params import QuadrotorParams
from quadilc.references import Hover, Reference
from quadilc.sim.grid import TimeGrid
from quadilc.sim.runner import SafetyBounds, Scenario, run_trial

#: The paper's input channels, in order.
CHANNELS = ("u1 thrust", "u2 roll", "u3 pitch", "u4 yaw")
#: Reference offsets the controller model takes as inputs: position x, y, z (m), yaw (rad).
REFERENCE_INPUTS = ("x", "y", "z", "psi")
#: Relative step of the central differences (scaled by max(1, |value|)).
FD_STEP = 1e-6
#: Periods before the linearization period at which the controller's Jacobians must agree
#: for it to count as time-invariant at hover (a loop recomputing less often than every
#: period is periodic, not time-invariant, and is refused).
INVARIANCE_PERIODS = 4
#: Relative disagreement of those Jacobians tolerated (finite-difference noise is ~1e-9).
INVARIANCE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class StateSpace:
    """``x_{k+1} = a x_k + b u_k``, ``y_k = c x_k + d u_k``, sampled every ``dt`` s.

    Attributes:
        a: (n, n); b: (n, m); c: (p, n); d: (p, m). n may be 0 (a static map).
        dt: the sampling period, s.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float

    def __post_init__(self) -> None:
        n, m, p = self.a.shape[0], self.b.shape[1], self.c.shape[0]
        for name, arr, shape in (("a", self.a, (n, n)), ("b", self.b, (n, m)),
                                 ("c", self.c, (p, n)), ("d", self.d, (p, m))):
            if arr.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name}: not finite (the linearization failed)")
        positive("dt", self.dt)

    @property
    def states(self) -> int:
        return int(self.a.shape[0])

    def spectral_radius(self) -> float:
        """Largest |eigenvalue| of ``a`` (< 1: asymptotically stable); 0 for n = 0."""
        if self.states == 0:
            return 0.0
        return float(np.max(np.abs(np.linalg.eigvals(self.a))))

    def pruned(self, unreachable: bool = True) -> StateSpace:
        """The model without the states no output sees (and, if ``unreachable``, those no
        input reaches), found on the structure of the matrices.

        Exact for finite-difference models, where an entry that does not depend on a
        variable is exactly 0 (the kernels never read it). The input-output map is
        unchanged; what goes are bookkeeping states (e.g. a law's unused slots, a rotor
        state overwritten every period), whose eigenvalues would otherwise count.
        """
        n = self.states
        if n == 0:
            return self
        seen = _closure(np.any(self.c != 0.0, axis=0), self.a.T != 0.0)
        keep = seen
        if unreachable:
            keep = keep & _closure(np.any(self.b != 0.0, axis=1), self.a != 0.0)
        idx = np.nonzero(keep)[0]
        return StateSpace(self.a[np.ix_(idx, idx)], self.b[idx], self.c[:, idx], self.d,
                          self.dt)

    def select(self, outputs: list[int] | slice, inputs: list[int] | slice | np.ndarray
               ) -> StateSpace:
        """The subsystem from ``inputs`` (indices, or a (m, k) input matrix) to ``outputs``."""
        c, d = self.c[outputs], self.d[outputs]
        if isinstance(inputs, np.ndarray) and inputs.ndim == 2:
            return StateSpace(self.a, self.b @ inputs, c, d @ inputs, self.dt)
        return StateSpace(self.a, self.b[:, inputs], c, d[:, inputs], self.dt)

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Frequency response ``c (e^{jωT} I − a)⁻¹ b + d`` at ``omega`` (F,) rad/s: (F, p, m)."""
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        z = np.exp(1j * w * self.dt)
        p, m = self.d.shape
        out = np.empty((w.size, p, m), dtype=complex)
        n = self.states
        if n == 0:
            out[:] = self.d
            return out
        eye = np.eye(n)
        for s in range(0, w.size, 256):
            zz = z[s:s + 256]
            mats = zz[:, None, None] * eye - self.a
            x = np.linalg.solve(mats, np.broadcast_to(self.b, (zz.size, n, m)).astype(complex))
            out[s:s + 256] = self.c @ x + self.d
        return out

    def dc_gain(self) -> np.ndarray:
        """The response at z = 1 (ω = 0), (p, m); a ValueError if ``a`` has a pole at 1."""
        n = self.states
        if n == 0:
            return self.d.copy()
        try:
            return self.c @ np.linalg.solve(np.eye(n) - self.a, self.b) + self.d
        except np.linalg.LinAlgError:
            raise ValueError("dc_gain: the model has a pole at z = 1 (an open integrator)") \
                from None

    def simulate(self, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Outputs (K, p) for inputs ``u`` (K, m) from ``x0`` (zeros by default)."""
        uu = np.asarray(u, dtype=float)
        x = np.zeros(self.states) if x0 is None else np.asarray(x0, dtype=float).copy()
        y = np.empty((uu.shape[0], self.c.shape[0]))
        for k in range(uu.shape[0]):
            y[k] = self.c @ x + self.d @ uu[k]
            x = self.a @ x + self.b @ uu[k]
        return y


def _closure(start: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """States reachable from ``start`` (n,) bool along ``edges[i, j]``: j → i."""
    mark = start.copy()
    frontier = np.nonzero(mark)[0]
    while frontier.size:
        nxt = np.nonzero(np.any(edges[:, frontier], axis=1) & ~mark)[0]
        mark[nxt] = True
        frontier = nxt
    return mark


def _jacobian(f: Callable[[np.ndarray], np.ndarray], x0: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian (m, n) of ``f`` at ``x0`` (n,)."""
    cols = []
    for j in range(x0.size):
        h = FD_STEP * max(1.0, abs(float(x0[j])))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        cols.append((f(xp) - f(xm)) / (2.0 * h))
    if not cols:
        return np.zeros((f(x0).size, 0))
    return np.column_stack(cols)


# ---- the plant

@dataclass(frozen=True)
class PlantPoint:
    """Where the plant is linearized: its own state (P,), actuator state (A,), input (4,)."""

    state: np.ndarray
    actuator: np.ndarray
    input: np.ndarray


def linearize_plant(vehicle: QuadrotorParams, point: PlantPoint, control_period: float,
                    substeps: int) -> StateSpace:
    """The plant over one control period, linearized at ``point``.

    State ``[plant state (P), actuator state (A)]`` (for the paper model the 12-state and the
    four rotor forces, N), input the commanded ``u`` (4,), held over the period, output the
    12-state at the start of the period (so the direct term is zero: what the controller
    measures at period k does not depend on the command of period k). No disturbance, healthy
    rotors at the vehicle's own ceiling.
    """
    plant = plant_kernel(vehicle)
    n_p, n_a = STATE_SIZES[type(plant)]
    n_sub = positive_int("plant_substeps", substeps)
    dt = positive("control_period", control_period) / n_sub
    d_zero = np.zeros((2 * n_sub + 1, 6))
    healthy = np.ones(4)
    ceiling = float(vehicle.max_rotor_thrust)
    z0 = np.concatenate([point.state, point.actuator]).astype(float)
    u0 = np.asarray(point.input, dtype=float)

    def step(v: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(v[:n_p])
        act = np.ascontiguousarray(v[n_p:n_p + n_a])
        advance(plant, x, act, np.ascontiguousarray(v[n_p + n_a:]), d_zero, dt, n_sub,
                ceiling, healthy)
        return np.concatenate([x, act])

    def sense(v: np.ndarray) -> np.ndarray:
        out = np.empty(12)
        observe(plant, np.ascontiguousarray(v[:n_p]), out)
        return out

    jac = _jacobian(step, np.concatenate([z0, u0]))
    n = n_p + n_a
    c = _jacobian(sense, z0)
    return StateSpace(jac[:, :n], jac[:, n:], c, np.zeros((12, 4)), float(control_period))


# ---- the controller

def rebuild(feedback: FeedbackController, reference: Reference, duration: float,
            law: Any = None) -> FeedbackController:
    """The same feedback law (settings, model, period, name) built for another reference
    and trial length ``duration`` s; ``law``: other settings in place of its own."""
    return FeedbackController(reference, feedback.model,
                              feedback.settings if law is None else law,
                              feedback.control_period, feedback.name, duration)


def _tables_field(bundle: Any, tables: Any) -> str | None:
    for name in getattr(bundle, "_fields", ()):
        if getattr(bundle, name) is tables:
            return name
    return None


def setpoint_controller(feedback: FeedbackController, reference: Reference, duration: float
                        ) -> FeedbackController:
    """``feedback``'s law built for ``reference`` as a *set point*: the tabulated position and
    yaw only, the reference's velocity, acceleration and attitude motion not fed forward.

    A step flown this way is the feedback loop's own step response (the response of the
    linear model to its reference input); with the derivatives fed forward a step shorter
    than the controller can follow commands the attitude rates its jerk implies instead.
    """
    ctl = rebuild(feedback, reference, duration)
    name = _tables_field(ctl.bundle, ctl.tables)
    if name is None:
        raise ValueError(f"controller: {feedback.name!r} keeps no reference tables in its "
                         "bundle; a set-point step cannot be flown with it")
    tb = ctl.tables
    attitude = np.zeros_like(tb.attitude)
    attitude[:, 2] = tb.attitude[:, 2]
    tables = tb._replace(velocity=np.zeros_like(tb.velocity),
                         acceleration=np.zeros_like(tb.acceleration), attitude=attitude)
    bundle: Any = ctl.bundle
    ctl.tables = tables
    ctl.bundle = bundle._replace(**{name: tables})
    return ctl


@dataclass(frozen=True)
class ControllerModel:
    """The controller linearized at a point: :class:`StateSpace` plus its input layout.

    State: the controller's carried state entries (``FeedbackController.carried_state``).
    Inputs, in order: the measured 12-state, the reference offsets :data:`REFERENCE_INPUTS`
    (x, y, z in m, ψ in rad; an offset of the current period's tabulated value only, its
    derivatives untouched), the feedforward (F,). Output: ``u`` (4,).

    Attributes:
        model: the state-space model.
        feedforward_size: F.
        reference_inputs: whether the reference offsets could be applied (the bundle holds
            the controller's reference tables); without them those columns are zero.
    """

    model: StateSpace
    feedforward_size: int
    reference_inputs: bool

    @property
    def measurement(self) -> slice:
        return slice(0, 12)

    @property
    def reference(self) -> slice:
        return slice(12, 16)

    @property
    def feedforward(self) -> slice:
        return slice(16, 16 + self.feedforward_size)


def _controller_map(ctl: FeedbackController, k: int, state: np.ndarray
                    ) -> tuple[Callable[[np.ndarray], np.ndarray], bool]:
    """``v = [meas (12), carried (nc), reference offsets (4), ff (F)] → [next carried, u]``."""
    carried = np.asarray(ctl.carried_state, dtype=np.int64)
    nc = carried.size
    bundle: Any = ctl.bundle
    field_name = _tables_field(bundle, ctl.tables)

    def offset_bundle(delta: np.ndarray) -> Any:
        if field_name is None or not np.any(delta):
            return bundle
        tb = ctl.tables
        pos = tb.position.copy()
        att = tb.attitude.copy()
        pos[k] += delta[:3]
        att[k, 2] += delta[3]
        return bundle._replace(**{field_name: tb._replace(position=pos, attitude=att)})

    def f(v: np.ndarray) -> np.ndarray:
        meas = np.ascontiguousarray(v[:12])
        cs = state.copy()
        cs[carried] = v[12:12 + nc]
        delta = v[12 + nc:16 + nc]
        ff = np.ascontiguousarray(v[16 + nc:])
        u = np.empty(4)
        step_controller(offset_bundle(delta), k, meas, cs, ff, u)
        return np.concatenate([cs[carried], u])

    return f, field_name is not None


def linearize_controller(ctl: FeedbackController, k: int, measurement: np.ndarray,
                         state: np.ndarray) -> ControllerModel:
    """``ctl``'s step at period ``k`` linearized at ``measurement`` (12,) and ``state`` (C,)."""
    carried = np.asarray(ctl.carried_state, dtype=np.int64)
    nc = carried.size
    f, has_ref = _controller_map(ctl, k, np.asarray(state, dtype=float))
    v0 = np.concatenate([measurement, state[carried], np.zeros(4),
                         np.zeros(ctl.feedforward_size)]).astype(float)
    jac = _jacobian(f, v0)
    cols_in = np.r_[0:12, 12 + nc:v0.size]  # measurement, reference, feedforward
    a = jac[:nc, 12:12 + nc]
    b = jac[:nc][:, cols_in]
    c = jac[nc:, 12:12 + nc]
    d = jac[nc:][:, cols_in]
    return ControllerModel(StateSpace(a, b, c, d, ctl.control_period), ctl.feedforward_size,
                           has_ref)


# ---- the operating point

@dataclass(frozen=True)
class HoverPoint:
    """A controller at hover after its settling flight.

    Attributes:
        plant: the plant's state, actuator state and the controller's command there.
        controller_state: the controller's full state (C,) before the next step.
        period: the control period index k at which the step is linearized.
        residual: the largest change of any plant or carried controller state over one
            further closed-loop period (SI units; 0 at an exact equilibrium).
    """

    plant: PlantPoint
    controller_state: np.ndarray
    period: int
    residual: float


def settle_at_hover(ctl: FeedbackController, vehicle: QuadrotorParams, substeps: int,
                    settle: float, point: tuple[float, float, float], law: Any = None,
                    longest: float | None = None, tolerance: float = 0.0,
                    bounds: SafetyBounds | None = None
                    ) -> tuple[FeedbackController, HoverPoint]:
    """Fly ``ctl``'s law (or ``law``) on a :class:`Hover` at ``point`` from the hover state;
    the hover-built controller and where it ended.

    The flight lasts ``settle`` s, then four times as long, ... up to ``longest`` s, until
    the residual (:class:`HoverPoint`) is at most ``tolerance``: slow integrators and
    estimates (a PID's integral, the MPC's disturbance estimate under a model error) take
    tens of seconds to reach the value that holds the hover.
    """
    duration = settle
    while True:
        hover_ctl, point_ = _settle_once(ctl, vehicle, substeps, duration, point, law, bounds)
        if point_.residual <= tolerance or longest is None or duration * 4 > longest:
            return hover_ctl, point_
        duration *= 4


def _settle_once(ctl: FeedbackController, vehicle: QuadrotorParams, substeps: int,
                 settle: float, point: tuple[float, float, float], law: Any,
                 bounds: SafetyBounds | None) -> tuple[FeedbackController, HoverPoint]:
    T = ctl.control_period
    ref = Hover(point=point)
    hover_ctl = rebuild(ctl, ref, settle, law)
    grid = TimeGrid(round(settle / T) * T, T, substeps)
    scenario = Scenario(params=vehicle, reference=ref, grid=grid,
                        bounds=bounds if bounds is not None else SafetyBounds())
    result = run_trial(scenario, hover_ctl)
    if not result.status.ok:
        raise ValueError(f"controller: {ctl.name!r} did not hold a hover for {settle} s "
                         f"({result.status})")
    x = np.ascontiguousarray(result.plant_states[-1], dtype=float)
    act = np.ascontiguousarray(result.rotor_states[-1], dtype=float)
    cs = hover_ctl.state.copy()
    k = hover_ctl.steps - 1
    # one more closed-loop period from there: the command at hover and the residual motion
    plant = plant_kernel(vehicle)
    meas = np.empty(12)
    observe(plant, x, meas)
    cs_next = cs.copy()
    u = np.empty(4)
    step_controller(hover_ctl.bundle, k, meas, cs_next, np.zeros(hover_ctl.feedforward_size),
                    u)
    x_next, act_next = x.copy(), act.copy()
    n_sub = substeps
    advance(plant, x_next, act_next, u, np.zeros((2 * n_sub + 1, 6)), T / n_sub, n_sub,
            float(vehicle.max_rotor_thrust), np.ones(4))
    carried = np.asarray(hover_ctl.carried_state, dtype=np.int64)
    moves = np.concatenate([x_next - x, act_next - act, cs_next[carried] - cs[carried]])
    residual = float(np.max(np.abs(moves))) if moves.size else 0.0
    return hover_ctl, HoverPoint(PlantPoint(x, act, u.copy()), cs, k, residual)


def check_time_invariant(ctl: FeedbackController, point: HoverPoint, measurement: np.ndarray,
                         model: ControllerModel) -> None:
    """A ValueError if the controller's Jacobians change over the last periods at hover."""
    meas = measurement
    ref = model.model
    scale = max([1.0] + [float(np.max(np.abs(m))) for m in (ref.a, ref.b, ref.c, ref.d)
                         if m.size])
    for back in range(1, INVARIANCE_PERIODS + 1):
        k = point.period - back
        if k < 0:
            break
        other = linearize_controller(ctl, k, meas, point.controller_state).model
        diff = max(float(np.max(np.abs(x - y))) if x.size else 0.0
                   for x, y in ((ref.a, other.a), (ref.b, other.b), (ref.c, other.c),
                                (ref.d, other.d)))
        if diff > INVARIANCE_TOLERANCE * scale:
            raise ValueError(f"controller: {ctl.name!r} is not time-invariant at hover (its "
                             f"step differs between periods {k} and {point.period}: a loop "
                             "that recomputes less often than every control period?); the "
                             "review linearizes single-rate loops only")


# ---- composing the loop

@dataclass(frozen=True)
class LinearLoop:
    """The plant and the controller models at one hover, and the loops they make.

    Closed-loop state ``[plant state, controller state]``. Inputs of :meth:`closed_loop`:
    the reference offsets (4) then the feedforward (F); outputs: the 12-state then ``u`` (4).
    """

    plant: StateSpace
    controller: ControllerModel

    def __post_init__(self) -> None:
        if np.any(self.plant.d):
            raise ValueError("plant: the measured state must not depend on the same "
                             "period's command")

    def _blocks(self) -> tuple[np.ndarray, ...]:
        p, k = self.plant, self.controller
        cm = k.model
        dy, dr = cm.d[:, k.measurement], cm.d[:, 12:]
        by, br = cm.b[:, k.measurement], cm.b[:, 12:]
        return p.a, p.b, p.c, cm.a, by, br, cm.c, dy, dr

    def closed_loop(self) -> StateSpace:
        """Reference offsets and feedforward → 12-state and ``u``."""
        ap, bp, cp, ac, by, br, cc, dy, dr = self._blocks()
        a = np.block([[ap + bp @ dy @ cp, bp @ cc], [by @ cp, ac]])
        b = np.vstack([bp @ dr, br])
        nc = ac.shape[0]
        c = np.vstack([np.hstack([cp, np.zeros((12, nc))]), np.hstack([dy @ cp, cc])])
        d = np.vstack([np.zeros((12, dr.shape[1])), dr])
        return StateSpace(a, b, c, d, self.plant.dt)

    def broken_at_input(self, channel: int) -> StateSpace:
        """The loop transfer ``L`` (SISO) at plant input ``channel`` (0..3), others closed.

        The loop is cut where the controller's command enters the plant: an injected ``v``
        replaces that channel, and ``w`` is what the controller commands on it. ``L = −w/v``
        (negative-feedback convention: closing the loop, ``v = w``, is ``1 + L = 0``).
        """
        if channel not in range(4):
            raise ValueError(f"channel: expected 0..3, got {channel!r}")
        ap, bp, cp, ac, by, _, cc, dy, _ = self._blocks()
        e = np.zeros((4, 1))
        e[channel, 0] = 1.0
        others = np.eye(4) - e @ e.T
        nc = ac.shape[0]
        a = np.block([[ap + bp @ others @ dy @ cp, bp @ others @ cc], [by @ cp, ac]])
        b = np.vstack([bp @ e, np.zeros((nc, 1))])
        c = -np.hstack([e.T @ dy @ cp, e.T @ cc])
        return StateSpace(a, b, c, np.zeros((1, 1)), self.plant.dt)


# ---- margins

def frequency_grid(dt: float, points: int = 2000, lowest: float = 1e-3) -> np.ndarray:
    """Log-spaced frequencies, rad/s, from ``lowest`` up to the Nyquist frequency π/dt."""
    top = math.pi / positive("dt", dt)
    low = positive("lowest", lowest)
    if low >= top:
        raise ValueError(f"lowest: {low} rad/s is not below the Nyquist frequency {top} rad/s")
    grid = np.logspace(math.log10(low), math.log10(top), positive_int("points", points))
    grid[-1] = top
    return grid


@dataclass(frozen=True)
class Margins:
    """Stability margins of one SISO loop transfer ``L`` (1 + L = 0 closes it).

    Meaningful when the closed loop is stable. None: no such crossing on the grid (e.g. no
    gain crossover: the phase and delay margins are unlimited).

    Attributes:
        crossover: the gain-crossover frequency (|L| = 1) whose phase margin is smallest in
            magnitude, rad/s (the loop bandwidth); crossovers: all of them, rad/s.
        phase_margin: 180° + ∠L at ``crossover``, deg (wrapped to (−180, 180]); negative:
            a phase *lead* of that size reaches −1 (possible in a stable loop whose broken
            open loop has poles on or outside the unit circle); phase_margins: at each of
            ``crossovers``.
        phase_crossover: frequency of the upper gain margin (∠L = −180°), rad/s.
        gain_margin: factor by which the loop gain may grow before instability, dB (> 0).
        gain_margin_low: factor by which it may shrink, dB (< 0; loops whose phase is below
            −180° at some frequency where |L| > 1, e.g. with integral action).
        delay_margin: the smallest extra loop delay that destabilizes, s: the minimum over
            crossovers of (phase margin mod 360°, rad) / ω.
        delay_margin_periods: the same in control periods.
        disk_margin: α = 2 / max_ω |S − T| (symmetric disk margin; S = 1/(1+L), T = L/(1+L)).
        disk_gain_margin: (low, high) gain variation the disk guarantees, dB; None: unbounded.
        disk_phase_margin: phase variation the disk guarantees, 2 atan(α/2), deg.
        sensitivity_peak: max_ω |S|, dB (1/|S|max is the distance of L from −1).
    """

    crossover: float | None
    crossovers: tuple[float, ...]
    phase_margin: float | None
    phase_margins: tuple[float, ...]
    phase_crossover: float | None
    gain_margin: float | None
    gain_margin_low: float | None
    delay_margin: float | None
    delay_margin_periods: float | None
    disk_margin: float
    disk_gain_margin: tuple[float | None, float | None]
    disk_phase_margin: float
    sensitivity_peak: float


def _siso(loop: StateSpace) -> Callable[[float], complex]:
    if loop.d.shape != (1, 1):
        raise ValueError(f"loop: expected a SISO model, got {loop.d.shape[0]} outputs and "
                         f"{loop.d.shape[1]} inputs")
    return lambda w: complex(loop.response(np.array([w]))[0, 0, 0])


def _roots(g: Callable[[float], float], grid: np.ndarray, values: np.ndarray) -> list[float]:
    """Zeros of ``g`` between grid points where ``values`` changes sign."""
    out = []
    for i in np.nonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)[0]:
        out.append(float(brentq(g, grid[i], grid[i + 1], xtol=1e-12 * grid[i + 1],
                                rtol=1e-12)))
    out.extend(float(grid[i]) for i in np.nonzero(values == 0.0)[0])
    return sorted(out)


def loop_margins(loop: StateSpace, grid: np.ndarray | None = None) -> Margins:
    """Gain, phase, delay and disk margins of the SISO loop transfer ``loop``.

    ``grid``: frequencies (rad/s, increasing, up to π/T; :func:`frequency_grid` by default).
    Crossings are found as sign changes on the grid and refined by Brent's method; the disk
    margin's peak is refined by a bounded scalar search around the largest grid value.
    """
    T = loop.dt
    w = frequency_grid(T) if grid is None else np.asarray(grid, dtype=float)
    evaluate = _siso(loop)
    resp = loop.response(w)[:, 0, 0]
    mag = np.abs(resp)
    # gain crossovers and their phase margins
    with np.errstate(divide="ignore"):
        logmag = np.log(mag)
    crossovers = _roots(lambda x: math.log(abs(evaluate(x))), w, logmag)
    pms = [math.degrees(np.angle(-evaluate(x))) for x in crossovers]
    # the crossover nearest to instability in phase: the smallest |PM|, lag or lead
    pm = min(pms, key=abs, default=None)
    wc = crossovers[pms.index(pm)] if pm is not None else None
    dms = [math.radians(p % 360.0) / x for p, x in zip(pms, crossovers, strict=True)]
    dm = min(dms, default=None)
    # phase crossovers (∠L = −180°: Im L = 0 with Re L < 0); the Nyquist frequency, where a
    # real system's response is real, is checked on its own
    inner = _roots(lambda x: evaluate(x).imag, w[:-1], resp.imag[:-1])
    phase_x = [x for x in inner if evaluate(x).real < 0.0]
    top = math.pi / T
    if w[-1] >= top * (1 - 1e-12) and evaluate(top).real < 0.0:
        phase_x.append(top)
    gms = [(-20.0 * math.log10(abs(evaluate(x))), x) for x in phase_x]
    upper = [g for g in gms if g[0] > 0.0]
    lower = [g for g in gms if g[0] < 0.0]
    gm = min(upper, default=None)
    gm_low = max(lower, default=None)
    # disk margin and sensitivity peak
    with np.errstate(divide="ignore", invalid="ignore"):
        s_minus_t = np.abs((1.0 - resp) / (1.0 + resp))
        sens = 1.0 / np.abs(1.0 + resp)
    i = int(np.nanargmax(s_minus_t))
    peak = float(s_minus_t[i])
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    if hi > lo:
        res = minimize_scalar(lambda x: -abs((1 - evaluate(x)) / (1 + evaluate(x))),
                              bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10 * hi})
        peak = max(peak, float(-res.fun))
    alpha = 2.0 / peak if peak > 0 else math.inf
    if alpha < 2.0:
        disk_gain: tuple[float | None, float | None] = (
            20.0 * math.log10((2.0 - alpha) / (2.0 + alpha)),
            20.0 * math.log10((2.0 + alpha) / (2.0 - alpha)))
    else:
        disk_gain = (None, None)
    return Margins(
        crossover=wc, crossovers=tuple(crossovers), phase_margin=pm, phase_margins=tuple(pms),
        phase_crossover=gm[1] if gm else None, gain_margin=gm[0] if gm else None,
        gain_margin_low=gm_low[0] if gm_low else None, delay_margin=dm,
        delay_margin_periods=None if dm is None else dm / T, disk_margin=alpha,
        disk_gain_margin=disk_gain, disk_phase_margin=math.degrees(2.0 * math.atan(alpha / 2)),
        sensitivity_peak=20.0 * math.log10(float(np.nanmax(sens))))


@dataclass(frozen=True)
class Bandwidth:
    """The −3 dB bandwidth of one closed-loop response to its reference.

    Attributes:
        output: which response (x, y, z, φ, θ, ψ).
        bandwidth: the lowest frequency at which |T(e^{jωT})| falls to |T(1)|/√2, rad/s;
            None if it stays above up to the Nyquist frequency.
        peak: max_ω |T| / |T(1)|, dB (resonance; 0 dB for a response that never overshoots
            its DC gain in frequency).
        dc_gain: T(1), the steady-state gain (1 for a loop with no steady error).
    """

    output: str
    bandwidth: float | None
    peak: float
    dc_gain: float


def bandwidth(response: StateSpace, output: str, grid: np.ndarray | None = None) -> Bandwidth:
    """:class:`Bandwidth` of the SISO closed-loop ``response`` (stable, no pole at z = 1)."""
    w = frequency_grid(response.dt) if grid is None else np.asarray(grid, dtype=float)
    evaluate = _siso(response)
    response = response.pruned()
    dc = float(response.dc_gain()[0, 0])
    if dc == 0.0:
        raise ValueError(f"{output}: the response has zero steady-state gain; no bandwidth")
    mag = np.abs(response.response(w)[:, 0, 0])
    level = abs(dc) / math.sqrt(2.0)
    below = np.nonzero(mag < level)[0]
    bw: float | None = None
    if below.size:
        i = int(below[0])
        if i == 0:
            bw = float(w[0])
        else:
            bw = float(brentq(lambda x: abs(evaluate(x)) - level, w[i - 1], w[i],
                              xtol=1e-12 * w[i], rtol=1e-12))
    return Bandwidth(output, bw, 20.0 * math.log10(float(np.max(mag)) / abs(dc)), dc)


# ---- the attitude loop alone

def _open_cascade(s: CascadeSettings) -> CascadeSettings:
    # a stateless position law with a negligible gain: the commanded acceleration is the
    # reference's plus the feedforward, so the feedforward sets the attitude command
    return replace(s, position=PIDGains(kp=1e-12, kd=0.0, ki=0.0))


def _open_se3(s: SE3Settings) -> SE3Settings:
    return replace(s, kx=1e-12, kv=1e-12)


#: The measured position and velocity (world frame), which the opened position loop ignores.
OUTER_MEASUREMENTS = [0, 1, 2, 6, 7, 8]

#: How each feedback family's position loop is opened (its law replaced by the feedforward
#: alone) to expose the attitude loop; a new family adds its own entry.
OUTER_LOOP_OPENERS: dict[type, Callable[[Any], Any]] = {
    CascadeSettings: _open_cascade, SE3Settings: _open_se3}


# ---- one controller's loops

@dataclass(frozen=True)
class LoopSettings:
    """How the loops are linearized.

    Attributes:
        hover: the hover point (x, y, z), m; yaw 0.
        settle: length of the settling flight at hover before linearizing, s; flown
            again four times as long, up to ``longest_settle`` s, until the hover's
            residual is at most ``residual_tolerance`` (SI units per period).
        points: frequencies on the log grid up to π/T; lowest: its lowest frequency, rad/s.
    """

    hover: tuple[float, float, float] = (0.0, 0.0, 1.0)
    settle: float = 2.0
    longest_settle: float = 128.0
    residual_tolerance: float = 1e-9
    points: int = 2000
    lowest: float = 1e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "hover", tuple(vector("hover", self.hover, 3).tolist()))
        positive("settle", self.settle)
        if positive("longest_settle", self.longest_settle) < self.settle:
            raise ValueError(f"longest_settle: {self.longest_settle} s is shorter than "
                             f"settle ({self.settle} s)")
        positive("residual_tolerance", self.residual_tolerance)
        positive_int("points", self.points)
        positive("lowest", self.lowest)


@dataclass(frozen=True)
class ChannelLoop:
    """The margins of the loop broken at one plant input channel."""

    channel: str
    margins: Margins


@dataclass(frozen=True)
class LoopAnalysis:
    """One feedback controller's linearized loops at hover on one vehicle.

    Attributes:
        controller: the feedback law's name.
        hover: the operating point.
        spectral_radius: of the closed loop at the control period (< 1: stable).
        channels: margins at u1..u4 (:data:`CHANNELS`).
        position: bandwidths of x, y, z to their references.
        attitude: bandwidths of φ, θ (the attitude loop alone: position loop opened, see
            docs/review-figures.md; None where that loop is unstable or the family has no
            registered way to open its position loop) and ψ (to its reference, the whole
            loop closed).
        Position and ψ bandwidths are computed only for a stable closed loop (else empty
        and None).
        loop: the linear models (plant, controller) themselves.
    """

    controller: str
    hover: HoverPoint
    spectral_radius: float
    channels: tuple[ChannelLoop, ...]
    position: tuple[Bandwidth, ...]
    attitude: tuple[Bandwidth | None, ...]
    loop: LinearLoop = field(repr=False)

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0


def check_commands_plant(ctl: FeedbackController) -> None:
    """A one-line ValueError unless ``ctl`` commands the plant's own input ``u`` (a law
    whose settings ask for an autopilot's setpoints, ``output`` other than "moments", is
    linearized with that autopilot only, which the review does not model)."""
    output = getattr(ctl.settings, "output", "moments")
    if output != "moments":
        raise ValueError(f"controllers: {ctl.name!r} commands an autopilot's {output!r} "
                         "setpoints; the review analyses controllers that command the "
                         "plant's thrust and moments")


def _observed(vehicle: QuadrotorParams, point: HoverPoint) -> np.ndarray:
    out = np.empty(12)
    observe(plant_kernel(vehicle), point.plant.state, out)
    return out


def linear_loop(ctl: FeedbackController, vehicle: QuadrotorParams, substeps: int,
                settings: LoopSettings) -> tuple[LinearLoop, HoverPoint]:
    """Settle ``ctl``'s law at hover on ``vehicle`` and linearize plant and controller."""
    hover_ctl, point = settle_at_hover(ctl, vehicle, substeps, settings.settle,
                                       settings.hover, longest=settings.longest_settle,
                                       tolerance=settings.residual_tolerance)
    plant = linearize_plant(vehicle, point.plant, ctl.control_period, substeps)
    meas = _observed(vehicle, point)
    model = linearize_controller(hover_ctl, point.period, meas, point.controller_state)
    check_time_invariant(hover_ctl, point, meas, model)
    return LinearLoop(plant, model), point


def _attitude_bandwidths(ctl: FeedbackController, vehicle: QuadrotorParams, substeps: int,
                         settings: LoopSettings, plant: StateSpace, grid: np.ndarray
                         ) -> tuple[Bandwidth | None, Bandwidth | None]:
    opener = OUTER_LOOP_OPENERS.get(type(ctl.settings))
    if opener is None:
        return None, None
    # the translation is free with the position loop open (a model error in mass makes the
    # vehicle climb or sink): one short flight settles the attitude loop's own states, and
    # the bound on the position error is lifted for it
    hover_ctl, point = settle_at_hover(ctl, vehicle, substeps, min(settings.settle, 1.0),
                                       settings.hover, opener(ctl.settings),
                                       bounds=SafetyBounds(max_position_error=1e6))
    model = linearize_controller(hover_ctl, point.period, _observed(vehicle, point),
                                 point.controller_state)
    if model.feedforward_size < 2:
        return None, None
    # the position loop open exactly: its negligible gain on position and velocity set to 0
    cut = model.model
    b, d = cut.b.copy(), cut.d.copy()
    b[:, OUTER_MEASUREMENTS] = 0.0
    d[:, OUTER_MEASUREMENTS] = 0.0
    model = replace(model, model=replace(cut, b=b, d=d))
    closed = LinearLoop(plant, model).closed_loop()
    # at hover with yaw ψ (0 here) the inversion commands θ = (a_x cos ψ + a_y sin ψ)/g and
    # φ = (a_x sin ψ − a_y cos ψ)/g for a horizontal acceleration (a_x, a_y)
    g, psi = float(ctl.model.gravity), 0.0
    ff_col = slice(4, 4 + model.feedforward_size)
    out = []
    for row, direction in ((3, (math.sin(psi), -math.cos(psi))),
                           (4, (math.cos(psi), math.sin(psi)))):
        mix = np.zeros((model.feedforward_size, 1))
        mix[0, 0], mix[1, 0] = g * direction[0], g * direction[1]
        sub = StateSpace(closed.a, closed.b[:, ff_col] @ mix, closed.c[[row]],
                         closed.d[[row], ff_col] @ mix, closed.dt).pruned()
        # the opened position loop leaves the translation free (poles at 1), but neither
        # reached from the attitude command nor seen in the angle: pruned away
        stable = sub.spectral_radius() < 1.0
        out.append(bandwidth(sub, "phi" if row == 3 else "theta", grid) if stable else None)
    return out[0], out[1]


def analyze_loops(ctl: FeedbackController, vehicle: QuadrotorParams, substeps: int = 10,
                  settings: LoopSettings | None = None) -> LoopAnalysis:
    """Margins at every input channel and the reference bandwidths of ``ctl`` at hover.

    ``ctl`` is a compiled feedback controller (any reference: its law is rebuilt for the
    hover); ``vehicle`` the true plant it flies; ``substeps`` the plant's RK4 steps per
    control period.
    """
    s = settings if settings is not None else LoopSettings()
    check_commands_plant(ctl)
    loop, point = linear_loop(ctl, vehicle, substeps, s)
    grid = frequency_grid(ctl.control_period, s.points, s.lowest)
    closed = loop.closed_loop()
    rho = closed.pruned(unreachable=False).spectral_radius()
    channels = tuple(ChannelLoop(name, loop_margins(loop.broken_at_input(i), grid))
                     for i, name in enumerate(CHANNELS))
    position: tuple[Bandwidth, ...] = ()
    yaw: Bandwidth | None = None
    if loop.controller.reference_inputs and rho < 1.0:
        position = tuple(bandwidth(closed.select([i], [i]), name, grid)
                         for i, name in enumerate(("x", "y", "z")))
        yaw = bandwidth(closed.select([5], [3]), "psi", grid)
    phi, theta = _attitude_bandwidths(ctl, vehicle, substeps, s, loop.plant, grid)
    return LoopAnalysis(ctl.name, point, rho, channels, position, (phi, theta, yaw), loop)


__all__ = ["CHANNELS", "check_commands_plant", "Bandwidth", "ChannelLoop", "ControllerModel",
           "HoverPoint", "LinearLoop", "LoopAnalysis", "LoopSettings", "Margins",
           "PlantPoint", "StateSpace", "analyze_loops", "bandwidth", "frequency_grid",
           "linear_loop", "linearize_controller", "linearize_plant", "loop_margins",
           "rebuild", "setpoint_controller", "settle_at_hover"]
