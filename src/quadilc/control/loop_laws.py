"""Per-axis loop laws of the cascade: the generic interface and the PID and sliding-mode laws.

A loop of the cascade (position x, y, z or attitude φ, θ, ψ) runs one law per axis. A law
is a settings dataclass (Python) that builds a kernel bundle (``bundle(control_period)``)
for which three compiled functions are registered (:func:`quadilc._dispatch.implements`):

- :func:`law_estimate` at the start of a step, when the last command was not cut to the
  rotor limits (a disturbance estimator updates here);
- :func:`law_command` the commanded acceleration of the axis (m/s² or rad/s²), as the
  reference's own acceleration plus the law's correction;
- :func:`law_predict` after allocation, with the acceleration actually applied.

Each axis owns four slots of the controller state from ``base``: ``[estimate or integral,
predicted position, predicted rate, held command]``; the first three carry over from one
step to the next (the learning layer linearizes through them). A new law is one module with
its settings, bundle and the three implementations, plus its registry entry
(:mod:`quadilc.control.mpc` is the MPC's).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numba

from quadilc._dispatch import implements
from quadilc._validate import finite, positive

#: Controller-state slots per axis, and which of them carry over between steps.
AXIS_SLOTS = 4
CARRIED_SLOTS = (0, 1, 2)


class LoopLaw(Protocol):
    """Settings of a per-axis law, as the cascade needs them."""

    def bundle(self, control_period: float, period: float) -> object:
        """The kernel bundle for a loop recomputing every ``period`` s (a multiple of
        ``control_period``)."""
        ...

    def lookahead(self, control_period: float) -> int:
        """Control periods of reference the law reads ahead of the current one."""
        ...


def law_estimate(law, cs, base, pos, rate, lim):  # type: ignore[no-untyped-def]
    """Update the axis's estimates from the measured ``pos``, ``rate`` (``lim`` (2,): the
    command bounds). Dispatched on ``law``'s type; compiled code only."""
    raise NotImplementedError


def law_command(law, cs, base, k, err, err_rate, table, col, lim):  # type: ignore[no-untyped-def]
    """``(acceleration, flags)`` of the axis at period ``k``; ``flags`` holds the
    :data:`~quadilc.control.base.FLAG_QP_FAILED` and ``FLAG_SLACK`` bits of the law (0 for
    laws without a QP).

    ``err``, ``err_rate`` are measured minus desired; ``table[:, col]`` is the reference's
    acceleration on the control grid (the law reads ``table[k, col]`` and, if it predicts,
    the rows ahead); ``lim`` (2,) bounds the command. The result is
    ``table[k, col] + correction``, unclipped.
    """
    raise NotImplementedError


def law_predict(law, cs, base, pos, rate, applied):  # type: ignore[no-untyped-def]
    """Record what the axis does next under the ``applied`` acceleration (a predictor)."""
    raise NotImplementedError


def periods_in(name: str, period: float, control_period: float) -> int:
    """``period`` as a whole number of control periods, or a ValueError naming ``name``."""
    ratio = period / control_period
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(f"{name}: {period} s is not a multiple of the control period "
                         f"{control_period} s")
    return n


@numba.njit(cache=True, inline="always")
def _sat(x):  # type: ignore[no-untyped-def]
    return min(1.0, max(-1.0, x))


def _check_correction(gain: float) -> None:
    g = finite("correction_gain", gain)
    if not 0.0 <= g <= 1.0:
        raise ValueError(f"correction_gain: must be in [0, 1], got {g}")


@numba.njit(cache=True, inline="always")
def disturbance_correction(cs, base, pos, rate, lim, gain, dt):  # type: ignore[no-untyped-def]
    """The input-disturbance estimate of a law without a model of its own (PID).

    Slots ``[d̂, predicted position, predicted rate]`` from ``base``: d̂ moves by ``gain``
    along the least-squares input that explains the one-step prediction error of a double
    integrator over ``dt`` s, and stays within half the command range ``lim`` (2,),
    exactly as the MPC's estimate (:mod:`quadilc.control.mpc`)."""
    b0, b1 = 0.5 * dt * dt, dt
    nb = b0 * b0 + b1 * b1
    d = cs[base] + gain * (b0 * (pos - cs[base + 1]) + b1 * (rate - cs[base + 2])) / nb
    span = 0.5 * max(abs(lim[0]), abs(lim[1]))
    cs[base] = min(span, max(-span, d))


@numba.njit(cache=True, inline="always")
def disturbance_prediction(cs, base, pos, rate, applied, dt):  # type: ignore[no-untyped-def]
    """Predict the axis one control period ahead under ``applied`` + d̂ (slots as above)."""
    a = applied + cs[base]
    cs[base + 1] = pos + dt * rate + 0.5 * dt * dt * a
    cs[base + 2] = rate + dt * a


# ---- PID

@dataclass(frozen=True)
class PIDGains:
    """Per-axis PID: ``a = a_ref + kp e + ki ∫e + kd ė`` (e = reference − measured).

    With ``correction_gain`` K > 0 the law also estimates the axis's input disturbance d̂
    from its one-step prediction error, as the MPC does (:func:`disturbance_correction`),
    and commands ``a − d̂``; the estimate is then its integral action, so ``ki`` must be 0.
    """

    kp: float
    kd: float
    ki: float = 0.0
    integral_limit: float = 1.0  # |∫e| bound, m s or rad s (anti-windup)
    correction_gain: float = 0.0

    def __post_init__(self) -> None:
        positive("kp", self.kp)
        finite("kd", self.kd)
        finite("ki", self.ki)
        positive("integral_limit", self.integral_limit)
        _check_correction(self.correction_gain)
        if self.correction_gain > 0.0 and self.ki != 0.0:
            raise ValueError("ki: must be 0 with a disturbance estimate (correction_gain > 0),"
                             " which is the law's integral action")

    def bundle(self, control_period: float, period: float) -> PIDLaw:
        n = periods_in("period", period, control_period)
        return PIDLaw(self.kp, self.ki, self.kd, self.integral_limit, n, n * control_period,
                      float(self.correction_gain), float(control_period))

    def lookahead(self, control_period: float) -> int:
        return 0


class PIDLaw(NamedTuple):
    kp: float
    ki: float
    kd: float
    integral_limit: float
    every: int  # control periods between recomputations
    dt: float  # s, the integration step (every × control period)
    correction_gain: float  # K of the disturbance estimate (0: none; slot 0 is then ∫e)
    control_period: float  # s


@implements(law_estimate, PIDLaw, nrt=False)
def _pid_estimate(law, cs, base, pos, rate, lim):  # type: ignore[no-untyped-def]
    if law.correction_gain > 0.0:
        disturbance_correction(cs, base, pos, rate, lim, law.correction_gain,
                               law.control_period)


@implements(law_command, PIDLaw, nrt=False)
def _pid_command(law, cs, base, k, err, err_rate, table, col, lim):  # type: ignore[no-untyped-def]
    estimated = law.correction_gain > 0.0
    if k % law.every == 0:
        e, ed = -err, -err_rate
        if estimated:
            cs[base + 3] = law.kp * e + law.kd * ed
        else:
            integ = cs[base] + e * law.dt
            integ = min(law.integral_limit, max(-law.integral_limit, integ))
            cs[base] = integ
            cs[base + 3] = law.kp * e + law.ki * integ + law.kd * ed
    if estimated:
        return table[k, col] + cs[base + 3] - cs[base], 0
    return table[k, col] + cs[base + 3], 0


@implements(law_predict, PIDLaw, nrt=False)
def _pid_predict(law, cs, base, pos, rate, applied):  # type: ignore[no-untyped-def]
    if law.correction_gain > 0.0:
        disturbance_prediction(cs, base, pos, rate, applied, law.control_period)


# ---- sliding mode

@dataclass(frozen=True)
class SMCGains:
    """Sliding mode on ``s = ė + λ e``: ``a = a_ref + λ ė + K sat(s/Φ) + k_s s``.

    Attributes:
        lam: λ, 1/s (surface slope).
        gain: K, m/s² or rad/s² (switching gain, bounds the matched disturbance it rejects).
        boundary: Φ, boundary-layer width (sat instead of sign: no chattering).
        linear: k_s, 1/s, linear reaching term.
    """

    lam: float
    gain: float
    boundary: float
    linear: float = 0.0

    def __post_init__(self) -> None:
        positive("lam", self.lam)
        positive("gain", self.gain)
        positive("boundary", self.boundary)
        finite("linear", self.linear)

    def bundle(self, control_period: float, period: float) -> SMCLaw:
        n = periods_in("period", period, control_period)
        return SMCLaw(self.lam, self.gain, self.boundary, self.linear, n)

    def lookahead(self, control_period: float) -> int:
        return 0


class SMCLaw(NamedTuple):
    lam: float
    gain: float
    boundary: float
    linear: float
    every: int


@implements(law_estimate, SMCLaw, nrt=False)
def _smc_estimate(law, cs, base, pos, rate, lim):  # type: ignore[no-untyped-def]
    pass


@implements(law_command, SMCLaw, nrt=False)
def _smc_command(law, cs, base, k, err, err_rate, table, col, lim):  # type: ignore[no-untyped-def]
    if k % law.every == 0:
        e, ed = -err, -err_rate
        s = ed + law.lam * e
        cs[base + 3] = law.lam * ed + law.gain * _sat(s / law.boundary) + law.linear * s
    return table[k, col] + cs[base + 3], 0


@implements(law_predict, SMCLaw, nrt=False)
def _smc_predict(law, cs, base, pos, rate, applied):  # type: ignore[no-untyped-def]
    pass

