"""The NewtonVecEnv contract on OrbitalNavigation-v0: SB3 boundary, torch path, seeding, graphs, errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

import newton_tasks  # noqa: F401  (registers the Gymnasium ids)
from newton_tasks import make_vec_env

ORBITAL = "OrbitalNavigation-v0"


def random_actions(seed: int, steps: int, worlds: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, worlds, 12)).astype(np.float32)


def rollout(env, actions: np.ndarray) -> list[np.ndarray]:
    """Observations and rewards of a numpy rollout from a fresh reset."""
    out = [np.concatenate(list(env.reset().values()), axis=1)]
    for a in actions:
        obs, reward, _, _ = env.step(a)
        out.append(np.concatenate([*obs.values(), reward[:, None]], axis=1))
    return out


def test_contract_over_a_short_episode(check_vec_env_contract):
    env = make_vec_env(ORBITAL, num_envs=3, device="cpu", seed=0, episode_steps=5)
    check_vec_env_contract(env)
    env.close()


def test_spaces_and_control_rate(orbital_random):
    env = orbital_random
    assert env.observation_space["state"].shape == (33,) and env.observation_space["proprio"].shape == (6,)
    assert env.action_space.shape == (12,)
    assert env.control_dt == pytest.approx(0.1)
    assert env.device == torch.device("cpu")
    assert make_vec_env(ORBITAL, num_envs=1, device=torch.device("cpu")).device == torch.device("cpu")
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1 and <= 1048576, got 0"):
        make_vec_env(ORBITAL, num_envs=0, device="cpu")


def test_truncation_at_300_steps_with_terminal_observation():
    env = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=4)
    env.reset()
    actions = np.full((4, 12), 0.5, dtype=np.float32)
    for t in range(1, 301):
        obs, _, done, infos = env.step(actions)
        assert done.all() == (t == 300) and done.any() == (t == 300)
    for info in infos:
        assert info["TimeLimit.truncated"] is True and info["episode"]["l"] == 300
        assert 0.0 <= info["episode"]["progress"] <= 1.0
        np.testing.assert_array_equal(info["terminal_observation"]["state"][:12], 0.5)  # last action
    np.testing.assert_array_equal(obs["state"][:, :12], 0.0)  # new episodes: no previous action
    assert not np.array_equal(obs["state"], np.stack([i["terminal_observation"]["state"] for i in infos]))
    _, _, done, infos = env.step(actions)
    assert not done.any() and all(set(info) == {"progress"} for info in infos)
    env.close()


def test_same_seed_same_rollout_other_seed_other_rollout():
    actions = random_actions(0, 40, 8)
    a = make_vec_env(ORBITAL, num_envs=8, device="cpu", seed=7)
    b = make_vec_env(ORBITAL, num_envs=8, device="cpu", seed=7)
    first = rollout(a, actions)
    for x, y in zip(first, rollout(b, actions)):
        np.testing.assert_array_equal(x, y)
    a.seed(7)
    for x, y in zip(first, rollout(a, actions)):
        np.testing.assert_array_equal(x, y)
    a.seed(8)
    assert not np.array_equal(first[0], rollout(a, actions[:1])[0])
    a.close()
    b.close()


def test_graph_replay_matches_eager_execution():
    fast_events = {"wrench_interval": (0.1, 0.3), "push_interval": (0.2, 0.4), "push_linear": (0.1, 0.1, 0.1),
                   "push_angular": (0.1, 0.1, 0.1)}
    actions = random_actions(1, 30, 4)
    graph = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=5, randomize=fast_events, episode_steps=10)
    eager = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=5, randomize=fast_events, episode_steps=10,
                         capture_graph=False)
    assert graph._graph is not None and eager._graph is None
    for x, y in zip(rollout(graph, actions), rollout(eager, actions)):
        np.testing.assert_array_equal(x, y)
    graph.close()
    eager.close()


def test_step_torch_matches_step():
    actions = random_actions(2, 12, 4)
    numpy_env = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=6, episode_steps=5)
    torch_env = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=6, episode_steps=5)
    obs_np = numpy_env.reset()
    obs_t = torch_env.reset_torch()
    for k in obs_np:
        np.testing.assert_array_equal(obs_np[k], obs_t[k].numpy())
    for a in actions:
        obs_np, reward_np, done_np, infos = numpy_env.step(a)
        obs_t, reward_t, terminated_t, truncated_t, info_t = torch_env.step_torch(torch.from_numpy(a))
        for k in obs_np:
            np.testing.assert_array_equal(obs_np[k], obs_t[k].numpy())
        np.testing.assert_array_equal(reward_np, reward_t.numpy())
        np.testing.assert_array_equal(done_np, (terminated_t | truncated_t).numpy())
        np.testing.assert_array_equal([i["progress"] for i in infos], info_t["progress"].numpy())
        for w in np.flatnonzero(done_np):
            for k, terminal in info_t["terminal_observation"].items():
                np.testing.assert_array_equal(infos[w]["terminal_observation"][k], terminal[w].numpy())
            assert infos[w]["episode"]["r"] == pytest.approx(float(info_t["episode"]["r"][w]))
    numpy_env.close()
    torch_env.close()


def test_step_torch_returns_copies(orbital_random):
    env = orbital_random
    obs = env.reset_torch()
    before = obs["state"].clone()
    env.step_torch(torch.ones(16, 12))
    torch.testing.assert_close(obs["state"], before)


def test_no_nan_or_inf_after_100k_random_world_steps():
    env = make_vec_env(ORBITAL, num_envs=256, device="cpu", seed=9, episode_steps=150,
                       randomize={"wrench_interval": (1.0, 3.0)})
    obs = env.reset_torch()
    generator = torch.Generator().manual_seed(0)
    finite = torch.ones((), dtype=torch.bool)
    for _ in range(400):  # 102,400 world-steps, crossing two auto-resets
        obs, reward, _, _, info = env.step_torch(torch.rand(256, 12, generator=generator) * 2 - 1)
        finite &= torch.isfinite(obs["state"]).all() & torch.isfinite(obs["proprio"]).all()
        finite &= torch.isfinite(reward).all() & torch.isfinite(info["terminal_observation"]["state"]).all()
    assert bool(finite)
    env.close()


def test_sb3_ppo_trains_on_the_vec_env_and_evaluate_policy_scores_it():
    env = make_vec_env(ORBITAL, num_envs=4, device="cpu", seed=10, episode_steps=20)
    model = PPO("MultiInputPolicy", env, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps == 256 and len(model.ep_info_buffer) > 0
    mean, std = evaluate_policy(model, env, n_eval_episodes=4)
    assert np.isfinite(mean) and np.isfinite(std)
    env.close()


def test_attribute_access(orbital_random):
    env = orbital_random
    assert env.get_attr("control_dt") == [pytest.approx(0.1)] * 16
    assert env.get_attr("episode_steps", indices=[0, 1]) == [300, 300]
    assert env.get_attr("render_mode") == [None] * 16
    env.set_attr("render_world", 3)
    assert env.render_world == 3
    env.set_attr("render_world", 0)
    assert env.env_method("set_degradation", "thruster_failure") == [None] * 16
    assert env.degradation.name == "thruster_failure"
    env.env_method("set_degradation", None)
    assert env.env_is_wrapped(gym.Wrapper) == [False] * 16
    with pytest.raises(ValueError, match="share one task"):
        env.set_attr("render_world", 1, indices=[0])
    with pytest.raises(AttributeError, match="no_such_attribute"):
        env.get_attr("no_such_attribute")


def test_bad_actions_raise_clear_errors(orbital_random):
    env = orbital_random
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(16, 12\)"):
        env.step(np.zeros((16, 11), dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(16, 12\)"):
        env.step(np.zeros(12, dtype=np.float32))
    nan = np.zeros((16, 12), dtype=np.float32)
    nan[3, 4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(nan)
    with pytest.raises(ValueError, match=r"shape \(16, 12\)"):
        env.step_torch(torch.zeros(16, 13))
    with pytest.raises(ValueError, match="NaN"):
        env.step_torch(torch.from_numpy(nan))
    with pytest.raises(TypeError, match=r"torch\.Tensor"):
        env.step_torch(nan)
    inf = np.zeros((16, 12), dtype=np.float32)
    inf[0, 0] = -np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step_torch(torch.from_numpy(inf))


def test_actions_outside_the_box_are_refused_not_clipped(orbital_random):
    """Nothing clips a command: 1e6 used to reach the observation (the previous action) as is."""
    env = orbital_random
    env.reset()
    big = np.zeros((16, 12), dtype=np.float32)
    big[2, 5] = 1e6
    with pytest.raises(ValueError, match=r"action out of the action space \[-1, 1\]: values from 0 to 1e\+06"):
        env.step(big)
    with pytest.raises(ValueError, match=r"action out of the action space \[-1, 1\]"):
        env.step_torch(torch.full((16, 12), -1.0001))
    obs, *_ = env.step(np.ones((16, 12), dtype=np.float32))  # the box's edges are inside it
    assert np.isfinite(obs["state"]).all()


def test_bad_names_raise_clear_errors(orbital_random):
    with pytest.raises(ValueError, match=r"unknown task 'Orbital-v9'.*OrbitalNavigation-v0"):
        make_vec_env("Orbital-v9")
    with pytest.raises(ValueError, match=r"unknown degradation 'engine_fire'.*thruster_failure"):
        orbital_random.set_degradation("engine_fire")
    with pytest.raises(ValueError, match="unknown degradation"):
        make_vec_env(ORBITAL, device="cpu", degradation="engine_fire")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['episode_length'\]"):
        make_vec_env(ORBITAL, device="cpu", episode_length=10)
    with pytest.raises(ValueError, match="unknown randomisation terms"):
        make_vec_env(ORBITAL, device="cpu", randomize={"gravity": 1.0})
    with pytest.raises(ValueError, match="render_mode"):
        make_vec_env(ORBITAL, device="cpu", render_mode="human")


def test_render_returns_an_rgb_image_of_the_chosen_world():
    env = make_vec_env(ORBITAL, num_envs=2, device="cpu", seed=11, render_mode="rgb_array", target_step=(0.3, 0.3))
    env.reset()
    for _ in range(10):
        env.step(np.zeros((2, 12), dtype=np.float32))
    image = env.render()
    assert image.shape == (192, 256, 3) and image.dtype == np.uint8
    assert (image.max(axis=2) > 40).sum() > 50, "spacecraft and target should be visible"
    env.render_world = 1
    assert not np.array_equal(env.render(), image)
    env.close()


def test_gymnasium_one_world_env_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(f"newton_tasks/{ORBITAL}", render_mode="rgb_array")
    check_env(env, skip_render_check=False)  # as gymnasium.make returns it
    check_env(env.unwrapped, skip_render_check=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and terminated is False and truncated is False and "progress" in info
    assert env.render().shape == (192, 256, 3)
    env.close()


def poison(env, field: str, world: int) -> None:
    """Put NaN into ``world``'s rows of a state array (each world holds an equal share), as a physics
    blow-up would."""
    values = getattr(env._state, field).numpy()
    rows = len(values) // env.num_envs
    values[world * rows:(world + 1) * rows] = np.nan
    getattr(env._state, field).assign(values)


@pytest.mark.parametrize("task, field", [(ORBITAL, "body_qd"), ("PlanetaryTraversal-v0", "joint_qd"),
                                         ("Screwdriving-v0", "joint_qd")])
def test_a_diverged_world_ends_truncated_at_its_last_finite_observation_and_restarts(task, field):
    """Without the guard NaN reaches the agent, and on the MuJoCo tasks the solver's warm start kept
    a diverged world NaN even after a reset."""
    env = make_vec_env(task, num_envs=2, device="cpu", randomize=False, seed=0)
    env.reset()
    actions = np.zeros((2, env.action_space.shape[0]), np.float32)
    for _ in range(3):
        acted, _, _, _ = env.step(actions)
    poison(env, field, 0)
    with pytest.warns(RuntimeWarning, match=r"world\(s\) \[0\] diverged"):
        obs, reward, done, infos = env.step(actions)
    assert done.tolist() == [True, False] and reward[0] == 0.0 and np.isfinite(reward).all()
    assert infos[0]["diverged"] is True and infos[0]["TimeLimit.truncated"] is True and "diverged" not in infos[1]
    for key in obs:
        np.testing.assert_array_equal(infos[0]["terminal_observation"][key], acted[key][0])
    episode = infos[0]["episode"]
    assert episode["l"] == 4 and np.isfinite(episode["r"]) and np.isfinite(episode["progress"])
    for _ in range(5):
        obs, reward, done, infos = env.step(actions)
        assert all(np.isfinite(v).all() for v in obs.values()) and np.isfinite(reward).all() and not done.any()
    env.close()


def test_step_torch_marks_diverged_worlds():
    env = make_vec_env(ORBITAL, num_envs=2, device="cpu", randomize=False, seed=0)
    env.reset_torch()
    actions = torch.zeros(2, 12)
    _, _, _, _, info = env.step_torch(actions)
    assert not info["diverged"].any()
    poison(env, "body_qd", 1)
    obs, reward, terminated, truncated, info = env.step_torch(actions)
    assert info["diverged"].tolist() == [False, True] and truncated.tolist() == [False, True]
    assert not terminated.any() and torch.isfinite(reward).all() and all(torch.isfinite(v).all() for v in obs.values())
    env.close()
