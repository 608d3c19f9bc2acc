"""The SB3 contract of DreamerV3: spaces, predict, save/load, callbacks, logging, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from tests.conftest import TEST_KWARGS
from tests.toy_envs import ChooseSide


def _rollout_actions(model, env, steps=15):
    obs, _ = env.reset(seed=3)
    state, start, actions = None, np.ones(1, bool), []
    for _ in range(steps):
        action, state = model.predict(obs[None], state, start, deterministic=True)
        actions.append(action)
        obs, *_ = env.step(action[0])
        start = np.zeros(1, bool)
    return np.stack(actions)


def test_predict_returns_actions_and_recurrent_state(trained_model):
    obs = np.stack([PointReach().reset(seed=i)[0] for i in range(3)])
    actions, state = trained_model.predict(obs)
    assert actions.shape == (3, 1) and np.all(np.abs(actions) <= 1.0)
    h, z, prev = state
    size = trained_model.policy.model_size
    assert h.shape == (3, size.deter) and z.shape == (3, size.stoch * size.classes) and prev.shape == (3, 1)
    single, _ = trained_model.predict(obs[0])
    assert single.shape == (1,)
    # The state carries memory: the same observation with another state gives another latent.
    _, state2 = trained_model.predict(obs, state, np.zeros(3, bool))
    assert not np.allclose(state2[0], state[0])
    # episode_start resets to the fresh state.
    a_fresh, s_fresh = trained_model.predict(obs, None, deterministic=True)
    a_reset, s_reset = trained_model.predict(obs, state2, np.ones(3, bool), deterministic=True)
    np.testing.assert_allclose(s_fresh[0], s_reset[0], atol=1e-6)
    np.testing.assert_allclose(a_fresh, a_reset, atol=1e-6)


def test_save_load_round_trip_is_exact(trained_model, tmp_path):
    path = tmp_path / "dreamer"
    trained_model.save(path)
    loaded = DreamerV3.load(path, env=PointReach())
    for (name, a), b in zip(trained_model.policy.state_dict().items(), loaded.policy.state_dict().values()):
        assert torch.equal(a, b), name
    np.testing.assert_array_equal(_rollout_actions(trained_model, PointReach()), _rollout_actions(loaded, PointReach()))
    saved_opt = trained_model.policy.optimizer.state_dict()["state"]
    loaded_opt = loaded.policy.optimizer.state_dict()["state"]
    assert saved_opt.keys() == loaded_opt.keys()
    assert all(torch.equal(saved_opt[k]["mu"], loaded_opt[k]["mu"]) for k in saved_opt)


def test_get_and_set_parameters(trained_model):
    params = trained_model.get_parameters()
    assert set(params) == {"policy", "policy.optimizer"}
    fresh = DreamerV3("MlpPolicy", PointReach(), seed=1, **TEST_KWARGS)
    fresh.set_parameters(params, exact_match=True)
    for a, b in zip(trained_model.policy.state_dict().values(), fresh.policy.state_dict().values()):
        assert torch.equal(a, b)


def test_load_into_env_with_other_spaces_fails_clearly(trained_model, tmp_path):
    path = tmp_path / "dreamer"
    trained_model.save(path)
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        DreamerV3.load(path, env=gym.make("CartPole-v1"))


def test_learn_continues_after_load(trained_model, tmp_path):
    path = tmp_path / "dreamer"
    trained_model.save(path)
    loaded = DreamerV3.load(path, env=PointReach())
    before = loaded._n_updates
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded._n_updates > before and loaded.num_timesteps == trained_model.num_timesteps + 100


def test_replay_buffer_save_load(trained_model, tmp_path):
    path = tmp_path / "replay.pt"
    trained_model.save_replay_buffer(path)
    other = DreamerV3("MlpPolicy", PointReach(), seed=1, **TEST_KWARGS)
    other.load_replay_buffer(path)
    assert len(other.replay_buffer) == len(trained_model.replay_buffer) > 0
    for key, value in trained_model.replay_buffer.data.items():
        assert torch.equal(other.replay_buffer.data[key], value), key


def test_callbacks_in_sb3_order_and_checkpoints(tmp_path):
    events = []

    class Recorder(BaseCallback):
        def _on_training_start(self):
            events.append("training_start")

        def _on_rollout_start(self):
            events.append("rollout_start")

        def _on_step(self):
            events.append("step")
            return True

        def _on_rollout_end(self):
            events.append("rollout_end")

        def _on_training_end(self):
            events.append("training_end")

    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    eval_env = Monitor(PointReach())
    callbacks = [
        Recorder(),
        CheckpointCallback(save_freq=40, save_path=str(tmp_path), name_prefix="ckpt"),
        EvalCallback(eval_env, eval_freq=50, n_eval_episodes=2, log_path=str(tmp_path), verbose=0),
    ]
    model.learn(100, callback=callbacks, progress_bar=True)
    assert events[0] == "training_start" and events[-1] == "training_end"
    assert events[1:4] == ["rollout_start", "step", "rollout_end"]
    assert events.count("step") == 100
    assert len(list(tmp_path.glob("ckpt_*_steps.zip"))) == 2
    assert (tmp_path / "evaluations.npz").exists()


def test_evaluate_policy_carries_the_recurrent_state_and_resets_it_per_episode(trained_model, monkeypatch):
    """SB3's evaluate_policy hands each step the state the previous predict returned and flags
    each episode's first step, and its score is that of a hand-written recurrent rollout."""
    calls = []
    predict = trained_model.predict

    def spy(obs, state=None, episode_start=None, deterministic=False):
        action, new_state = predict(obs, state, episode_start, deterministic)
        calls.append((state, np.array(episode_start), new_state))
        return action, new_state

    monkeypatch.setattr(trained_model, "predict", spy)
    env = Monitor(PointReach())
    env.reset(seed=3)
    mean, _ = evaluate_policy(trained_model, env, n_eval_episodes=2, deterministic=True)
    assert len(calls) == 2 * 20 and calls[0][0] is None
    for step, ((state, start, _), (_, _, previous)) in enumerate(zip(calls[1:], calls[:-1]), start=1):
        assert all(x is y for x, y in zip(state, previous)), f"step {step} did not get the last state"
        assert bool(start[0]) == (step % 20 == 0), f"episode start flag wrong at step {step}"

    monkeypatch.undo()
    env = PointReach()
    env.reset(seed=3)
    returns = []
    for _ in range(2):
        obs, _ = env.reset()
        state, start, total, done = None, np.ones(1, bool), 0.0, False
        while not done:
            action, state = trained_model.predict(obs[None], state, start, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action[0])
            total, start, done = total + reward, np.zeros(1, bool), terminated or truncated
        returns.append(total)
    assert mean == pytest.approx(np.mean(returns), abs=1e-5)  # Monitor rounds returns to 6 decimals


def test_logging_writes_train_and_rollout_keys(tmp_path):
    from stable_baselines3.common.logger import configure

    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(120, log_interval=1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for key in ("rollout/ep_rew_mean", "time/fps", "train/loss", "train/loss_dyn", "train/imag_return"):
        assert key in header, key


def test_many_envs_dict_observations_and_discrete_actions():
    vec = make_vec_env(lambda: PointReach(dict_obs=True), n_envs=3, seed=0)
    model = DreamerV3("MultiInputPolicy", vec, seed=0, **TEST_KWARGS)
    model.learn(150)
    assert model.num_timesteps == 150 and model._n_updates > 0
    assert model.replay_buffer.n_envs == 3
    discrete = DreamerV3("MlpPolicy", ChooseSide(), seed=0, **TEST_KWARGS)
    discrete.learn(120)
    action, _ = discrete.predict(ChooseSide().reset(seed=0)[0])
    assert action.shape == () or action.shape == (1,)
    assert 0 <= int(np.asarray(action).reshape(-1)[0]) < 3
    # terminal records were stored: ChooseSide ends early when the target is reached
    assert discrete.replay_buffer.data["is_last"].any()


def test_seeding_reproduces_training():
    a = DreamerV3("MlpPolicy", PointReach(), seed=7, **TEST_KWARGS).learn(100)
    b = DreamerV3("MlpPolicy", PointReach(), seed=7, **TEST_KWARGS).learn(100)
    for x, y in zip(a.policy.state_dict().values(), b.policy.state_dict().values()):
        assert torch.equal(x, y)


class _NanObs(PointReach):
    def step(self, action):
        obs, reward, term, trunc, info = super().step(action)
        return obs * np.nan, reward, term, trunc, info


class _NanReward(PointReach):
    def step(self, action):
        obs, _reward, term, trunc, info = super().step(action)
        return obs, float("nan"), term, trunc, info


def test_bad_input_raises_clear_errors(trained_model):
    obs = PointReach().reset(seed=0)[0]
    with pytest.raises(ValueError, match="observation 'observation' contains NaN"):
        trained_model.predict(obs * np.inf)
    with pytest.raises(ValueError, match="observation 'state' contains NaN"):
        DreamerV3("MultiInputPolicy", PointReach(dict_obs=True), **TEST_KWARGS).predict({"state": obs * np.nan})
    with pytest.raises(ValueError, match="contains NaN"):
        DreamerV3("MlpPolicy", _NanObs(), **TEST_KWARGS).learn(5)
    with pytest.raises(ValueError, match="non-finite reward"):
        DreamerV3("MlpPolicy", _NanReward(), **TEST_KWARGS).learn(5)
    with pytest.raises(ValueError, match="NaN or inf"):
        trained_model.policy.from_env_action(np.array([[np.nan]]))
    with pytest.raises(TypeError, match=r"the env returned rewards that are not numbers: \[None, None\]"):
        DreamerV3("MlpPolicy", _NoneRewards(DummyVecEnv([PointReach] * 2)), **TEST_KWARGS).learn(5)


class _NoneRewards(VecEnvWrapper):
    """A VecEnv whose rewards are None."""

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        return obs, [None] * self.num_envs, dones, infos


def test_bad_recurrent_states_and_observations_are_named(trained_model):
    obs = PointReach().reset(seed=0)[0][None]
    _, (h, z, prev) = trained_model.predict(obs)
    with pytest.raises(ValueError, match="recurrent state passed to predict contains NaN or inf"):
        trained_model.predict(obs, state=(h * np.nan, z, prev))
    with pytest.raises(ValueError, match=r"recurrent state \(h, z, prev_action\) has shapes .*\(1, 5\)"):
        trained_model.predict(obs, state=(h, z[:, :5], prev))
    with pytest.raises(TypeError, match=r"state must be the \(h, z, prev_action\)"):
        trained_model.predict(obs, state=h)
    with pytest.raises(ValueError, match=r"episode_start has 3 entries for 1 observation"):
        trained_model.predict(obs, state=(h, z, prev), episode_start=np.ones(3, bool))
    with pytest.raises(TypeError, match="got a dict with keys \\['observation'\\]"):
        trained_model.predict({"observation": obs})
    dict_model = DreamerV3("MultiInputPolicy", PointReach(dict_obs=True), **TEST_KWARGS)
    with pytest.raises(TypeError, match="so an observation is a dict; got an array"):
        dict_model.predict(obs)


class _SpaceEnv(PointReach):
    def __init__(self, observation_space=None, action_space=None):
        super().__init__()
        if observation_space is not None:
            self.observation_space = observation_space
        if action_space is not None:
            self.action_space = action_space


@pytest.mark.parametrize(
    "obs_space, error, match",
    [
        (spaces.Dict({"a": spaces.Dict({"b": spaces.Box(-1, 1, (2,))})}), NotImplementedError, "Nested"),
        (spaces.Box(0, 255, (16, 16, 3), np.uint8), ValueError, "use CnnPolicy"),
        (spaces.Dict({"a": spaces.Discrete(3)}), TypeError, "only Box"),
    ],
)
def test_unsupported_observation_spaces_are_refused(obs_space, error, match):
    with pytest.raises(error, match=match):
        DreamerV3("MultiInputPolicy" if isinstance(obs_space, spaces.Dict) else "MlpPolicy",
                  _SpaceEnv(observation_space=obs_space), **TEST_KWARGS)


def test_unsupported_action_space_is_refused():
    with pytest.raises(AssertionError, match="only supports"):
        DreamerV3("MlpPolicy", _SpaceEnv(action_space=spaces.MultiDiscrete([2, 2])), **TEST_KWARGS)


def test_bad_hyper_parameters_are_refused():
    with pytest.raises(ValueError, match="unknown DreamerV3 hyper-parameters"):
        DreamerV3("MlpPolicy", PointReach(), config={"imag_lenght": 3})
    with pytest.raises(ValueError, match="unknown model size"):
        DreamerV3("MlpPolicy", PointReach(), size="size3m")


def test_observation_of_the_wrong_shape_is_refused(trained_model):
    with pytest.raises(ValueError, match="observation 'observation' has shape"):
        trained_model.predict(np.zeros((2, 3), np.float32))  # size divisible by 2, shape still wrong
