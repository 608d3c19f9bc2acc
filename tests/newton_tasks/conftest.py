"""Shared fixtures of the newton_tasks tests: envs built once per session, and a VecEnv contract check.

Every env here runs on the CPU so the tests need no GPU; kernels compile once into ~/.cache/warp.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
import torch

from newton_tasks import NewtonVecEnv, make_vec_env

ORBITAL = "OrbitalNavigation-v0"


@pytest.fixture(scope="session")
def orbital_thrusters() -> NewtonVecEnv:
    """12 nominal worlds that start at rest (world i fires thruster i in the thruster tests)."""
    env = make_vec_env(ORBITAL, num_envs=12, device="cpu", randomize=False, seed=0,
                       reset_velocity=0.0, reset_angular_velocity=0.0)
    yield env
    env.close()


@pytest.fixture(scope="session")
def orbital_random() -> NewtonVecEnv:
    """16 worlds with the default domain randomisation."""
    env = make_vec_env(ORBITAL, num_envs=16, device="cpu", seed=1)
    yield env
    env.close()


def _check_vec_env_contract(env: NewtonVecEnv, steps: int | None = None) -> None:
    """Check shapes, dtypes, auto-reset and episode infos of a NewtonVecEnv over one full episode.

    Build the env with a short ``episode_steps`` (e.g. 5): this runs ``episode_steps`` steps through
    the numpy path and two through ``step_torch``.
    """
    W, space = env.num_envs, env.observation_space
    assert isinstance(space, gym.spaces.Dict) and isinstance(env.action_space, gym.spaces.Box)
    assert env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    T = steps or env.task.config.episode_steps
    obs = env.reset()
    for key, box in space.spaces.items():
        assert obs[key].shape == (W, *box.shape) and obs[key].dtype == np.float32, key
    rng = np.random.default_rng(0)
    for t in range(1, T + 1):
        actions = rng.uniform(-1, 1, (W, *env.action_space.shape)).astype(np.float32)
        obs, reward, done, infos = env.step(actions)
        assert set(obs) == set(space.spaces)
        assert all(obs[k].shape == (W, *space[k].shape) and obs[k].dtype == np.float32 for k in obs)
        assert reward.shape == (W,) and reward.dtype == np.float32
        assert done.shape == (W,) and done.dtype == bool
        assert len(infos) == W and all(0.0 <= info["progress"] <= 1.0 for info in infos)
        assert all(np.isfinite(obs[k]).all() for k in obs) and np.isfinite(reward).all()
        if t < T:
            assert not done.any(), f"episode ended early at step {t}"
            assert all("terminal_observation" not in info for info in infos)
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert set(info["episode"]) == {"r", "l", "t", "progress"} and info["episode"]["l"] == T
        assert set(info["terminal_observation"]) == set(space.spaces)
        assert all(info["terminal_observation"][k].shape == space[k].shape for k in space.spaces)
    obs_t = env.reset_torch()
    actions_t = torch.zeros((W, *env.action_space.shape), device=env.device)
    obs_t, reward_t, terminated_t, truncated_t, info_t = env.step_torch(actions_t)
    assert all(v.device == env.device and v.dtype == torch.float32 and v.shape[0] == W for v in obs_t.values())
    assert reward_t.shape == (W,) and reward_t.dtype == torch.float32
    assert terminated_t.dtype == torch.bool and truncated_t.dtype == torch.bool
    assert info_t["progress"].shape == (W,)
    assert set(info_t["terminal_observation"]) == set(space.spaces)
    assert set(info_t["episode"]) == {"r", "l", "progress"}


@pytest.fixture(scope="session")
def check_vec_env_contract() -> Callable[..., None]:
    """``check_vec_env_contract(env)``: the VecEnv contract for any task (use a short ``episode_steps``)."""
    return _check_vec_env_contract
