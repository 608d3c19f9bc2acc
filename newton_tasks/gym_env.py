"""``NewtonGymEnv``: one world of a task as a Gymnasium ``Env`` (what ``gymnasium.make`` returns)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .vec_env import make_vec_env


class NewtonGymEnv(gym.Env):
    """A single-world :class:`~newton_tasks.NewtonVecEnv`, with Gymnasium's reset/step semantics.

    Args:
        task_id: a registered task id.
        render_mode: ``"rgb_array"`` or ``None``.
        **kwargs: passed to :func:`~newton_tasks.make_vec_env` (``device``, ``degradation``,
            ``randomize``, task ``Config`` fields); the default device is the CPU.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, task_id: str, render_mode: str | None = None, **kwargs: Any):
        kwargs.setdefault("device", "cpu")
        self.venv = make_vec_env(task_id, num_envs=1, render_mode=render_mode, **kwargs)
        self.observation_space = self.venv.observation_space
        self.action_space = self.venv.action_space
        self.render_mode = render_mode
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / self.venv.control_dt)}

    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per step."""
        return self.venv.control_dt

    def set_degradation(self, name: str | None) -> None:
        """Switch the failure mode (``None``: nominal)."""
        self.venv.set_degradation(name)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.venv.seed(seed)
        obs = self.venv.reset()
        return {k: v[0] for k, v in obs.items()}, {}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        obs, reward, done, infos = self.venv.step(action[None])
        info = dict(infos[0])
        terminated = truncated = False
        if done[0]:
            next_obs = info.pop("terminal_observation")
            truncated = bool(info["TimeLimit.truncated"])
            terminated = not truncated
        else:
            next_obs = {k: v[0] for k, v in obs.items()}
        return next_obs, float(reward[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self.venv.render()

    def close(self) -> None:
        self.venv.close()
