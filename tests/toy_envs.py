"""Small Gymnasium envs for the agent's tests: fast, deterministic, and unsolvable by chance.

The continuous toy, ``PointReach``, is the examples' own (:mod:`experiments.toy`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class ChooseSide(gym.Env):
    """Discrete twin of ``experiments.toy.PointReach``: three actions (left, stay, right); terminates on
    reaching the target."""

    def __init__(self, episode_length: int = 20) -> None:
        self.episode_length = episode_length
        self.observation_space = spaces.Box(-5.0, 5.0, (2,), np.float32)
        self.action_space = spaces.Discrete(3)

    def _obs(self):
        return np.array([self.x, self.target], np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = 0
        self.target = int(self.np_random.choice([-3, 3]))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.x += int(action) - 1
        self.t += 1
        reached = self.x == self.target
        reward = 1.0 if reached else -0.05
        return self._obs(), reward, reached, self.t >= self.episode_length, {}
