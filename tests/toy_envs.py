"""Small Gymnasium envs for the agent's tests: fast, deterministic, and unsolvable by chance."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class PointReach(gym.Env):
    """Move a point on a line to a random target: reward -|x - target| per step, 20 steps.

    A random policy scores about -12 per episode; a good one about -3. ``gain`` scales how far
    an action moves the point, so tests can change the dynamics (a weaker motor).
    """

    metadata = {"render_modes": []}

    def __init__(self, gain: float = 0.3, episode_length: int = 20, dict_obs: bool = False) -> None:
        self.gain = gain
        self.episode_length = episode_length
        self.dict_obs = dict_obs
        box = spaces.Box(-2.0, 2.0, (2,), np.float32)
        self.observation_space = spaces.Dict({"state": box}) if dict_obs else box
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self):
        obs = np.array([self.x, self.target], np.float32)
        return {"state": obs} if self.dict_obs else obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = 0.0
        self.target = float(self.np_random.uniform(-1.0, 1.0))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.x = float(np.clip(self.x + self.gain * float(np.clip(action[0], -1, 1)), -2.0, 2.0))
        self.t += 1
        reward = -abs(self.x - self.target)
        progress = float(np.exp(-abs(self.x - self.target)))
        return self._obs(), reward, False, self.t >= self.episode_length, {"progress": progress}


class ChooseSide(gym.Env):
    """Discrete twin of PointReach: three actions (left, stay, right); terminates on reaching the target."""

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
