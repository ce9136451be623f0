"""A Gymnasium environment: one episode is one trial of a quadilc scenario.

Optional (``pip install 'quadilc[gym]'``). The action is the paper's input
``[u1 u2 u3 u4]`` (N, N, N, N·m), held for one control period; the observation is the
measured 12-state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (with the scenario's measurement noise and
sensor faults, as a controller would receive it); the reward is minus the squared position
error (m²) at the end of the period. The period is the one every quadilc simulation flies
(:mod:`quadilc.sim.loop`): rotor limits, lag, faults and RK4 with the disturbance at every
stage. An episode ends (terminated) when the trial diverges, crashes or reaches a safety
stop, and is truncated at the scenario's duration. Stochastic disturbances and noise get a
new trial index every episode, drawn from the environment's own generator, so
``reset(seed=s)`` reproduces an episode exactly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadilc.experiments.config import load_config
from quadilc.sim import loop
from quadilc.sim.runner import PreparedTrial, Scenario, prepare

DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "paper.toml"


class QuadrotorTrackingEnv(gym.Env):  # type: ignore[misc]
    """Track ``scenario.reference`` with thrust and moments as actions.

    Args:
        scenario: the flight; default: the scenario of ``config``.
        config: a scenario file (default: the packaged ``paper.toml``).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, config: str | Path | None = None):
        if scenario is None:
            scenario = load_config(config or DEFAULT_CONFIG).scenario
        self.scenario = scenario
        p = scenario.params
        big = 1e3 * p.weight
        t_max = 4 * p.max_rotor_thrust if np.isfinite(p.max_rotor_thrust) else big
        t_min = 4 * p.min_rotor_thrust if np.isfinite(p.min_rotor_thrust) else -big
        m_max = (2 * (p.max_rotor_thrust - p.min_rotor_thrust)
                 if p.has_rotor_limits else big)
        y_max = 4 * p.yaw_moment_coefficient * m_max / 2
        self._low = np.array([t_min, -m_max, -m_max, -y_max], np.float32)
        self._high = np.array([t_max, m_max, m_max, y_max], np.float32)
        self.action_space = spaces.Box(self._low, self._high)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(12,), dtype=np.float64)
        self._k = 0
        self._over = True
        self._prep: PreparedTrial | None = None
        self._state: loop.LoopState | None = None
        self._log: loop.TrialLog | None = None
        self._obs = np.zeros(12)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        trial = int(self.np_random.integers(0, 2**31 - 1))
        self._prep = prepare(self.scenario, trial)
        self._state = self._prep.new_state()
        self._log = self._prep.new_log(0)
        self._k = 0
        self._over = False
        return self._observe(), {"trial": trial, "t": 0.0}

    def _observe(self) -> np.ndarray:
        assert self._prep is not None and self._state is not None and self._log is not None
        if self._k < self._prep.steps:
            loop.sense_period(self._k, self._prep.data, self._state, self._obs)
        else:  # after the last period there is no measurement: the true state
            self._obs[:] = self._log.states[self._k]
        return np.nan_to_num(self._obs, nan=0.0, posinf=1e6, neginf=-1e6)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._over or self._prep is None or self._state is None or self._log is None:
            raise RuntimeError("step: the episode has ended (or never began); call reset()")
        u = np.clip(np.asarray(action, dtype=float), self._low, self._high)
        k = self._k
        code = loop.actuate_period(k, self._prep.data, self._state, u, self._log)
        self._k = k + 1
        x = self._log.states[self._k]
        err = x[:3] - self._prep.data.reference[self._k]
        reward = -float(err @ err) if np.all(np.isfinite(err)) else -1e6
        terminated = code != loop.GO
        truncated = not terminated and self._k >= self._prep.steps
        self._over = terminated or truncated
        info = {"t": self._k * self.scenario.grid.control_period, "stop_code": int(code)}
        return self._observe(), reward, terminated, truncated, info
