"""The closed-loop period, compiled once: measurement, controller, actuation, plant, bounds.

Everything that happens in one control period of a trial is here, once, and every way of
flying uses it: :func:`quadilc.sim.runner.run_trial` (a whole trial in :func:`fly` when the
controller is compiled, or :func:`sense` / :func:`actuate` around a Python controller's
``compute``), the batch rollouts, the Gymnasium environment and the learning layer's
linearization. Per period ``k``:

1. :func:`sense_period` — the measurement chain (the plant's 12-state plus noise, or noisy
   sensors and a state estimator, :mod:`quadilc.sim.sensing`), or the sensor fault of the
   period (a frozen or NaN measurement);
2. the controller (:func:`~quadilc.control.base.controller_step`, dispatched on its bundle);
3. :func:`actuate_period` — the plant over the period (:func:`~quadilc.plant.integrators.
   plant_period`: rotor limits, lag, faults, RK4 with the disturbance at every stage), each
   command acting from its effective time (latency), the logs, and the bounds that end a
   trial.

The bundles are built once per trial in Python (:func:`quadilc.sim.runner.prepare`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from quadilc.control.base import controller_step
from quadilc.plant.integrators import plant_observe
from quadilc.sim.autopilot import drive
from quadilc.sim.faults import MEAS_HOLD, MEAS_NAN
from quadilc.sim.sensing import Commands, measure, next_switch, push_command

#: Why :func:`fly` or :func:`actuate_period` stopped: nothing, a non-finite command, a
#: non-finite state, the safety stop distance, the position-error bound, the tilt bound,
#: the floor.
GO, BAD_COMMAND, NONFINITE, SAFETY_STOP, POSITION, TILT, FLOOR = range(7)


class Sensor(NamedTuple):
    """What the controller is given instead of the true state.

    Attributes:
        chain: the measurement chain's bundle (:mod:`quadilc.sim.sensing`: the true state
            plus noise, or noisy sensors and a state estimator).
        mode: (N,) int64 per period (sensor faults, :mod:`quadilc.sim.faults`): MEAS_OK,
            MEAS_HOLD (the last delivered measurement again) or MEAS_NAN (a NaN vector).
    """

    chain: object
    mode: np.ndarray


class Actuation(NamedTuple):
    """Per period: rotor efficiency (N, 4), rotor force ceiling (N,), N (faults), and the
    plant step from which the period's command acts (N,) int64 (latency,
    :class:`~quadilc.sim.sensing.Latency`; ``k × substeps`` without one)."""

    efficiency: np.ndarray
    ceiling: np.ndarray
    effective: np.ndarray


class Bounds(NamedTuple):
    """When a trial ends (:class:`~quadilc.sim.runner.SafetyBounds`; inf/−inf: never)."""

    stop_distance: float
    max_position_error: float
    max_tilt: float
    floor: float


class LoopData(NamedTuple):
    """Everything constant over one trial.

    Attributes:
        plant: the plant's kernel bundle.
        disturbance: (2 N S + 1, 6) at half plant steps, N and N·m.
        plant_dt: plant step, s; substeps: S plant steps per control period.
        sensor, actuation: see those classes.
        reference: desired position at the control instants, (N + 1, 3), m.
        bounds: see :class:`Bounds`.
        autopilot: what a command means (:mod:`quadilc.sim.autopilot`): the plant's input,
            or setpoints for a simulated flight controller's inner loop.
    """

    plant: object
    disturbance: np.ndarray
    plant_dt: float
    substeps: int
    sensor: Sensor
    actuation: Actuation
    reference: np.ndarray
    bounds: Bounds
    autopilot: object


class LoopState(NamedTuple):
    """What changes over a trial besides the controller: updated in place.

    Attributes:
        plant: the plant state (its own layout, e.g. the 12-state for the paper model).
        actuator: the actuator state (4,), e.g. rotor forces, N.
        delivered: the last measurement delivered to the controller (12,), NaN before any.
        sensing: the measurement chain's own state (an estimator's estimate).
        commands: the commands issued and not yet acting (latency).
        scratch: (12,) work array for the true 12-state.
        autopilot: a simulated autopilot's own state (integrators).
    """

    plant: np.ndarray
    actuator: np.ndarray
    delivered: np.ndarray
    sensing: np.ndarray
    commands: Commands
    scratch: np.ndarray
    autopilot: np.ndarray


class TrialLog(NamedTuple):
    """Per period of one trial, written by the kernels (N periods; rows past the end of an
    early-stopped trial are left as allocated).

    Attributes:
        states: true 12-state at the control instants, (N + 1, 12).
        plant_states: the plant's own state at the control instants, (N + 1, P).
        actuator: actuator state at the control instants, (N + 1, 4).
        measurements: what the controller received, (N, 12).
        controller_states: controller state before each step, (N, C).
        inputs: commanded input, (N, 4); applied: input the rotors produced at the start of
            each period, (N, 4).
        flags: the controller's FLAG_* bits, (N,) int64.
    """

    states: np.ndarray
    plant_states: np.ndarray
    actuator: np.ndarray
    measurements: np.ndarray
    controller_states: np.ndarray
    inputs: np.ndarray
    applied: np.ndarray
    flags: np.ndarray


@numba.njit(cache=True)
def sense_period(k, data, st, out):  # type: ignore[no-untyped-def]
    """The measurement of period ``k`` into ``out`` (12,) (:func:`fly` makes the same calls)."""
    plant_observe(data.plant, st.plant, st.scratch)
    sense_from(k, data.sensor, st, st.scratch, out)


@numba.njit(cache=True)
def sense_from(k, sensor, st, true12, out):  # type: ignore[no-untyped-def]
    """The measurement of period ``k`` into ``out`` (12,), given the true 12-state."""
    mode = sensor.mode[k]
    if mode == MEAS_NAN:
        for i in range(12):
            out[i] = math.nan
        return
    if mode == MEAS_HOLD:
        held = True
        for i in range(12):
            if not math.isfinite(st.delivered[i]):
                held = False
        if held:
            for i in range(12):
                out[i] = st.delivered[i]
            return
    measure(sensor.chain, k, true12, st.sensing, out)
    for i in range(12):
        st.delivered[i] = out[i]


@numba.njit(cache=True)
def violation(x, ref, b):  # type: ignore[no-untyped-def]
    """Why the 12-state ``x`` ends the trial against the desired position ``ref`` (3,) and
    the :class:`Bounds` ``b`` (a stop code; GO if it does not)."""
    for i in range(12):
        if not math.isfinite(x[i]):
            return NONFINITE
    e0 = x[0] - ref[0]
    e1 = x[1] - ref[1]
    e2 = x[2] - ref[2]
    err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if err > b.stop_distance:
        return SAFETY_STOP
    if err > b.max_position_error:
        return POSITION
    if abs(x[3]) > b.max_tilt or abs(x[4]) > b.max_tilt:
        return TILT
    if x[2] < b.floor:
        return FLOOR
    return GO


@numba.njit(cache=True)
def actuate_period(k, data, st, u, log):  # type: ignore[no-untyped-def]
    """Fly period ``k`` under the command ``u`` (4,); log it; the stop code of instant k + 1.

    :func:`fly` makes the same calls, written out in its loop: keep the two alike (the tests
    fly both ways and compare bit for bit)."""
    s = data.substeps
    cmd = st.commands
    _queue(k, data, cmd, u, log)
    act = data.actuation
    ceiling = act.ceiling[k]
    efficiency = act.efficiency[k]
    step, end = k * s, (k + 1) * s
    while step < end:  # one segment per command acting within the period
        stop = _switch(cmd, step, end)
        applied = drive(data.autopilot, data.plant, st, cmd.active,
                        data.disturbance[2 * step: 2 * stop + 1], data.plant_dt, stop - step,
                        ceiling, efficiency)
        if step == k * s:
            _log_applied(k, applied, log)
        step = stop
    return _settle(k, data, st, log)


# The period's bookkeeping, compiled without reference counting: in a kernel compiled with
# it, every read of a bundle's array field costs an atomic increment and decrement, which
# made this bookkeeping cost about half as much as the plant's ten RK4 steps. These allocate
# nothing, so they need no reference counts.
@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _queue(k, data, cmd, u, log):  # type: ignore[no-untyped-def]
    for i in range(4):
        log.inputs[k, i] = u[i]
    push_command(cmd, u, data.actuation.effective[k])


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _switch(cmd, step, end):  # type: ignore[no-untyped-def]
    return min(end, next_switch(cmd, step))


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _log_applied(k, applied, log):  # type: ignore[no-untyped-def]
    for i in range(4):
        log.applied[k, i] = applied[i]


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _settle(k, data, st, log):  # type: ignore[no-untyped-def]
    for i in range(4):
        log.actuator[k + 1, i] = st.actuator[i]
    for i in range(st.plant.shape[0]):
        log.plant_states[k + 1, i] = st.plant[i]
    x = log.states[k + 1]
    plant_observe(data.plant, st.plant, x)
    return violation(x, data.reference[k + 1], data.bounds)


@numba.njit(cache=True, nogil=True)
def fly(k0, data, ctrl, cs, ffs, st, log):  # type: ignore[no-untyped-def]
    """Fly control periods ``k0 .. N−1`` with a compiled controller.

    ``ctrl`` is the controller's kernel bundle, ``cs`` its state (updated in place), ``ffs``
    (N, F) the feedforward of each period. Returns ``(code, k)``: ``(GO, N)`` after the last
    period, else the stop code and the period after which the trial stopped (for
    BAD_COMMAND, the period whose command was not finite). Runs without the GIL, so
    threads fly trials side by side (:func:`quadilc.sim.batch.simulate_batch`).
    """
    # The bodies of sense_period and actuate_period, written out (the same calls in the same
    # order): called, or inlined by numba (which binds the bundles to new variables), each
    # paid an atomic reference-count increment and decrement per period for every array of
    # the bundles it was passed, about 100 per period, ~1 ms of a 20 s trial.
    n = data.sensor.mode.shape[0]
    s = data.substeps
    meas = np.empty(12)
    u = np.empty(4)
    for k in range(k0, n):
        plant_observe(data.plant, st.plant, st.scratch)
        sense_from(k, data.sensor, st, st.scratch, meas)
        _log_step(k, meas, cs, log)
        log.flags[k] = controller_step(ctrl, k, meas, cs, ffs[k], u)
        if not _finite_command(k, u, log):
            return BAD_COMMAND, k
        _queue(k, data, st.commands, u, log)
        step, end = k * s, (k + 1) * s
        while step < end:
            stop = _switch(st.commands, step, end)
            applied = drive(data.autopilot, data.plant, st, st.commands.active,
                            data.disturbance[2 * step: 2 * stop + 1], data.plant_dt,
                            stop - step, data.actuation.ceiling[k],
                            data.actuation.efficiency[k])
            if step == k * s:
                _log_applied(k, applied, log)
            step = stop
        code = _settle(k, data, st, log)
        if code != GO:
            return code, k
    return GO, n


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _log_step(k, meas, cs, log):  # type: ignore[no-untyped-def]
    for i in range(12):
        log.measurements[k, i] = meas[i]
    for i in range(cs.shape[0]):
        log.controller_states[k, i] = cs[i]


@numba.njit(cache=True, _nrt=False)  # type: ignore[call-overload]
def _finite_command(k, u, log):  # type: ignore[no-untyped-def]
    """False (and the command logged) when the command ``u`` is not finite."""
    for i in range(4):
        if not math.isfinite(u[i]):
            for j in range(4):
                log.inputs[k, j] = u[j]
            return False
    return True
