"""A Gymnasium environment: one episode is one trial of a quadilc scenario.

Optional (``pip install 'quadilc[gym]'``). The action is the paper's input
``[u1 u2 u3 u4]`` (N, N, N, N·m), held for one control period; the observation is the
measured 12-state ``[x y z φ θ ψ ẋ ẏ ż φ̇ θ̇ ψ̇]`` (with the scenario's measurement noise); the
reward is minus the squared position error (m²) at the end of the period. An episode ends
(terminated) when the trial diverges or crashes, and is truncated at the scenario's
duration. Stochastic disturbances and noise get a new trial index every episode, drawn
from the environment's own generator, so ``reset(seed=s)`` reproduces an episode exactly.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from quadilc.experiments.config import load_config
from quadilc.plant.integrators import ActuatorModel, advance_period
from quadilc.sim.runner import Scenario, bound_violation, initial_rotor_forces, initial_state


class QuadrotorTrackingEnv(gym.Env):  # type: ignore[misc]
    """Track ``scenario.reference`` with thrust and moments as actions."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | None = None, config: str | None = None):
        if scenario is None:
            from quadilc.cli import DEFAULT_CONFIG

            scenario = load_config(config or DEFAULT_CONFIG).scenario
        self.scenario = scenario
        p = scenario.params
        grid = scenario.grid
        self._act = ActuatorModel(p)
        self._times = grid.times
        self._ref = scenario.reference.evaluate(self._times).position
        self._half = grid.half_step_times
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
        self._x = np.zeros(12)
        self._rotor = np.zeros(4)
        self._d = np.zeros((1, 6))
        self._noise = np.zeros((1, 12))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        sc = self.scenario
        trial = int(self.np_random.integers(0, 2**31 - 1))
        self._d = np.ascontiguousarray(sc.disturbance.realize(self._half, trial), dtype=float)
        n = sc.grid.steps
        self._noise = sc.noise.sample(n, trial) if sc.noise is not None else np.zeros((n, 12))
        self._x = initial_state(sc.params, sc.reference, sc.initial)
        self._rotor = initial_rotor_forces(sc.params, sc.reference, self._x, sc.initial)
        self._k = 0
        return self._observe(), {"trial": trial, "t": 0.0}

    def _observe(self) -> np.ndarray:
        k = min(self._k, self._noise.shape[0] - 1)
        return (self._x + self._noise[k]).astype(np.float64)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = np.clip(np.asarray(action, dtype=float), self._low, self._high)
        grid = self.scenario.grid
        k, s = self._k, grid.plant_substeps
        advance_period(self._x, self._rotor, u, self._d[2 * k * s: 2 * (k + 1) * s + 1],
                       grid.plant_dt, s, self._act.params_array, self._act.f_min,
                       self._act.f_max, self._act.tau)
        self._k = k + 1
        reason = bound_violation(self._x, self._ref[self._k], self.scenario.bounds)
        err = self._x[:3] - self._ref[self._k]
        reward = -float(err @ err) if np.all(np.isfinite(err)) else -1e6
        if not np.all(np.isfinite(self._x)):
            self._x = np.nan_to_num(self._x, nan=0.0, posinf=1e6, neginf=-1e6)
        terminated = bool(reason)
        truncated = not terminated and self._k >= grid.steps
        info = {"t": self._k * grid.control_period, "reason": reason}
        return self._observe(), reward, terminated, truncated, info
