"""One test per defect of issue 14: discrete offsets, crash-safe and checked files, replay
streams, argument validation, clashing observation keys and what adaptation leaves behind."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from experiments.tasks import make_env
from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import FreezePolicy
from tests.conftest import TEST_KWARGS


@pytest.fixture(scope="module")
def saved_path(tmp_path_factory, trained_model) -> pathlib.Path:
    path = tmp_path_factory.mktemp("reliability") / "model.zip"
    trained_model.save(path)
    return path


@pytest.fixture(scope="module")
def probe(saved_path) -> DreamerV3:
    """A loaded copy for the tests of refused arguments, which must leave it unchanged."""
    return DreamerV3.load(saved_path, env=PointReach())


# ----- 1. Discrete(start=k) ----------------------------------------------------------------------


class OffsetChoice(gym.Env):
    """Three actions numbered -1, 0, 1 (``Discrete(3, start=-1)``); refuses anything else."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-5.0, 5.0, (2,), np.float32)
        self.action_space = spaces.Discrete(3, start=-1)
        self.received: list[int] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        if not self.action_space.contains(int(action)):
            raise ValueError(f"action {action} outside {self.action_space}")
        self.received.append(int(action))
        self.t += 1
        return np.full(2, float(action), np.float32), 0.0, False, self.t >= 10, {}


def test_discrete_actions_keep_the_spaces_start():
    env = OffsetChoice()
    model = DreamerV3("MlpPolicy", env, seed=0, **TEST_KWARGS)
    model.learn(12)
    assert env.received and set(env.received) <= {-1, 0, 1}
    action, _ = model.predict(np.zeros(2, np.float32))
    assert int(action) in (-1, 0, 1)
    one_hot = model.policy.from_env_action(np.array([-1, 1]))
    np.testing.assert_array_equal(one_hot, [[1, 0, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"out of range \[-1, 2\)"):
        model.policy.from_env_action(np.array([2]))


# ----- 2. saves that survive a failure, loads that name the file ---------------------------------


def _failing_torch_save(monkeypatch):
    """Make the next ``torch.save`` write a few bytes and then fail, like a full disk or a kill."""
    real = torch.save

    def broken(obj, file, *args, **kwargs):
        file.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    return real


def test_a_failed_save_keeps_the_previous_files(trained_model, tmp_path, monkeypatch):
    model_path, replay_path = tmp_path / "model.zip", tmp_path / "replay.pt"
    trained_model.save(model_path)
    trained_model.save_replay_buffer(replay_path)
    before = model_path.read_bytes(), replay_path.read_bytes()
    _failing_torch_save(monkeypatch)
    with pytest.raises(OSError, match="disk full"):
        trained_model.save(model_path)
    with pytest.raises(OSError, match="disk full"):
        trained_model.save_replay_buffer(replay_path)
    monkeypatch.undo()
    assert (model_path.read_bytes(), replay_path.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip", "replay.pt"]  # no temporary left
    DreamerV3.load(model_path, env=PointReach())


def test_truncated_and_foreign_files_are_named(trained_model, saved_path, tmp_path):
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(saved_path.read_bytes()[: saved_path.stat().st_size // 3])
    with pytest.raises(ValueError, match=r"truncated\.zip' is truncated"):
        DreamerV3.load(truncated)
    ppo = tmp_path / "ppo.zip"
    PPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32).save(ppo)
    with pytest.raises(ValueError, match=r"ppo\.zip' is not a DreamerV3 checkpoint.*stable_baselines3"):
        DreamerV3.load(ppo)
    replay = tmp_path / "replay.pt"
    trained_model.save_replay_buffer(replay)
    replay.write_bytes(replay.read_bytes()[:1000])
    with pytest.raises(ValueError, match=r"replay\.pt' is truncated"):
        trained_model.load_replay_buffer(replay)
    with pytest.raises(ValueError, match=r"ppo\.zip' is truncated or not a file saved by sb3_dreamer"):
        trained_model.load_replay_buffer(ppo)


def test_replay_file_holds_only_the_filled_part(tmp_path):
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, buffer_size=100_000, **TEST_KWARGS)
    model.learn(100)
    path = tmp_path / "replay.pt"
    model.save_replay_buffer(path)
    capacity_bytes = sum(v.numel() * v.element_size() for v in model.replay_buffer.data.values())
    assert path.stat().st_size < capacity_bytes / 100
    other = DreamerV3("MlpPolicy", PointReach(), seed=1, buffer_size=100_000, **TEST_KWARGS)
    other.load_replay_buffer(path)
    assert all(torch.equal(other.replay_buffer.data[k], v) for k, v in model.replay_buffer.data.items())


def test_replay_from_another_checkpoint_is_refused(saved_path, tmp_path):
    model = DreamerV3.load(saved_path, env=PointReach())
    early = tmp_path / "early.pt"
    model.save_replay_buffer(early)
    model.learn(20, reset_num_timesteps=False)
    with pytest.raises(ValueError, match="different checkpoints"):
        model.load_replay_buffer(early)
    model.load_replay_buffer(early, check_counters=False)


# ----- 3. replay streams ---------------------------------------------------------------------------


def test_replay_with_another_number_of_streams_is_refused(trained_model, tmp_path):
    path = tmp_path / "three.pt"
    three = DreamerV3("MlpPolicy", make_vec_env(PointReach, n_envs=3, seed=0), seed=0, **TEST_KWARGS)
    three.learn(60)
    three.save_replay_buffer(path)
    one = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    with pytest.raises(ValueError, match=r"holds 3 env streams .* this replay has 1 streams"):
        one.load_replay_buffer(path)
    assert one.replay_buffer.n_envs == 1 and len(one.replay_buffer) == 0


# ----- 4. adaptation arguments ---------------------------------------------------------------------


class _Timed(gym.Wrapper):
    def __init__(self, env, control_dt):
        super().__init__(env)
        self.control_dt = control_dt


BAD_ADAPTATION = [
    ({"world_model_lr": -0.01}, "world_model_lr=-0.01"),
    ({"world_model_lr": math.nan}, "world_model_lr=nan"),
    ({"actor_critic_lr": 0.0}, "actor_critic_lr=0.0"),
    ({"actor_critic_lr": math.inf}, "actor_critic_lr=inf"),
    ({"train_ratio": -1000.0}, "train_ratio=-1000.0"),
    ({"train_ratio": 0.0}, r"train_ratio=0.0 is out of range: need a finite number > 0"),
    ({"minutes": math.nan}, "minutes=nan"),
    ({"minutes": math.inf}, "minutes=inf"),
    ({"action_noise": -0.1}, "action_noise=-0.1"),
    ({"action_noise": math.nan}, "action_noise=nan"),
    ({"policy_anchor": -1.0}, "policy_anchor=-1.0"),
    ({"steps": 0}, "steps=0"),
    ({"log_interval": 0}, "log_interval=0"),
    ({"freeze": ("rssm.sequence_model",)}, "freeze=.* must be a preset name or a FreezePolicy"),
]


@pytest.mark.parametrize("method", ["reward_free_adapt", "adapt"])
@pytest.mark.parametrize("kwargs, match", BAD_ADAPTATION, ids=[m for _, m in BAD_ADAPTATION])
def test_bad_adaptation_arguments_are_refused(probe, method, kwargs, match):
    model = probe
    n_updates, kwargs = model._n_updates, dict(kwargs)
    minutes = kwargs.pop("minutes", 0.05)
    with pytest.raises((ValueError, TypeError), match=match):
        getattr(model, method)(_Timed(PointReach(), 0.1), minutes, **kwargs)
    assert model._n_updates == n_updates


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan])
def test_a_bad_control_dt_is_refused(probe, dt):
    with pytest.raises(ValueError, match="the env's control_dt="):
        probe.reward_free_adapt(_Timed(PointReach(), dt), minutes=1.0)


def test_freeze_policy_checks_its_arguments():
    with pytest.raises(TypeError, match="sequence of part names"):
        FreezePolicy("rssm.sequence_model")
    with pytest.raises(ValueError, match=r"losses\['dyn'\]=nan"):
        FreezePolicy(("rssm.sequence_model",), {"dyn": math.nan})
    with pytest.raises(ValueError, match=r"losses\['rec'\]=inf"):
        FreezePolicy(("decoder",), {"rec": math.inf})
    with pytest.raises(TypeError, match="freeze=3"):
        FreezePolicy.resolve(3)


# ----- 5. observation keys that clash with replay fields -------------------------------------------


@pytest.mark.parametrize("key", ["action", "reward", "is_first", "is_last", "is_terminal", "demonstrated", "deter",
                                 "stoch"])
def test_observation_keys_that_clash_with_replay_fields_are_refused(key):
    class Clash(PointReach):
        def __init__(self):
            super().__init__(dict_obs=True)
            self.observation_space = spaces.Dict({"state": self.observation_space["state"],
                                                  key: spaces.Box(-1, 1, (1,), np.float32)})

    with pytest.raises(ValueError, match=f"observation keys \\['{key}'\\] clash with replay fields"):
        DreamerV3("MultiInputPolicy", Clash(), **TEST_KWARGS)


# ----- 6. adaptation leaves the model's run state as it was ----------------------------------------


def test_adaptation_restores_counters_logger_and_episode_statistics(saved_path, tmp_path):
    model = DreamerV3.load(saved_path, env=PointReach(), learning_starts=33)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(40, reset_num_timesteps=False)
    names = ("num_timesteps", "_total_timesteps", "_n_updates", "_episode_num", "_num_timesteps_at_start")
    before = {name: getattr(model, name) for name in names}
    logger, episodes, own_env = model.logger, list(model.ep_info_buffer), model.env
    env = make_env("PointReach", broken=True, randomize=False)
    model.reward_free_adapt(env, steps=40, train_ratio=256.0, world_model_lr=1e-4)
    model.adapt(env, steps=40, train_ratio=256.0, world_model_lr=1e-4)
    assert {name: getattr(model, name) for name in names} == before
    assert model.logger is logger and list(model.ep_info_buffer) == episodes
    assert model.env is own_env and episodes


# ----- 7. constructor and load arguments -----------------------------------------------------------


class _Spaces(PointReach):
    def __init__(self, observation_space):
        super().__init__()
        self.observation_space = observation_space


BAD_CONSTRUCTOR = [
    ({"train_ratio": math.nan}, "train_ratio=nan"),
    ({"train_ratio": math.inf}, "train_ratio=inf"),
    ({"buffer_size": 0}, "buffer_size=0"),
    ({"buffer_size": -5}, "buffer_size=-5"),
    ({"buffer_size": 10}, r"buffer_size=10 is out of range: 1 env stream\(s\) .* need buffer_size >= 33"),
    ({"batch_size": 2.5}, "batch_size=2.5 must be an integer"),
    ({"learning_rate": -1.0}, "learning_rate=-1.0"),
    ({"learning_starts": -1}, "learning_starts=-1"),
    ({"config": {"imag_length": 0}}, r"config\['imag_length'\]=0"),
    ({"config": {"horizon": 0}}, r"config\['horizon'\]=0"),
    ({"config": {"lam": 2.0}}, r"config\['lam'\]=2.0 is out of range: need a finite number in \[0, 1\]"),
    ({"config": {"unimix": -1.0}}, r"config\['unimix'\]=-1.0"),
    ({"config": {"scale_rec": math.nan}}, r"config\['scale_rec'\]=nan"),
    ({"config": {"imag_last": 40}}, r"config\['imag_last'\]=40 is out of range: need an integer in \[0, 32\]"),
    ({"config": {"retnorm_low": 95.0, "retnorm_high": 5.0}}, "retnorm_low"),
    ({"config": "fast"}, "config='fast' must be a dict"),
    ({"amp": "yes"}, "amp='yes' must be True, False or None"),
    ({"seed": "a"}, "seed='a' must be an integer"),
    ({"seed": -1}, "seed=-1"),
    ({"device": 3}, "device must be 'auto', a device name or a torch.device, got 3"),
    ({"device": "gpu:x"}, "device='gpu:x' is not a torch device"),
]


@pytest.mark.parametrize("kwargs, match", BAD_CONSTRUCTOR, ids=[m[:40] for _, m in BAD_CONSTRUCTOR])
def test_bad_constructor_arguments_are_refused(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        DreamerV3("MlpPolicy", PointReach(), **{**TEST_KWARGS, **kwargs})


@pytest.mark.parametrize("space, match", [
    (spaces.Box(-1, 1, (0,), np.float32), r"observation 'observation' has shape \(0,\) with no elements"),
    (spaces.Dict({}), "empty Dict"),
])
def test_empty_observation_spaces_are_refused(space, match):
    with pytest.raises(ValueError, match=match):
        DreamerV3("MultiInputPolicy" if isinstance(space, spaces.Dict) else "MlpPolicy", _Spaces(space),
                  **TEST_KWARGS)


def test_a_policy_that_is_neither_an_alias_nor_a_class_is_named():
    with pytest.raises(TypeError, match=r"policy must be one of \['CnnPolicy', 'MlpPolicy', 'MultiInputPolicy'\] "
                                        r"or a DreamerPolicy class, got 42"):
        DreamerV3(42, PointReach(), **TEST_KWARGS)
    with pytest.raises(ValueError, match="unknown policy policy='CnnLstmPolicy'"):
        DreamerV3("CnnLstmPolicy", PointReach(), **TEST_KWARGS)


@pytest.mark.skipif(torch.cuda.is_available(), reason="the warning is for machines without a CUDA device")
def test_asking_for_cuda_without_one_warns_instead_of_falling_back_silently(saved_path):
    with pytest.warns(UserWarning, match="device='cuda' was asked for, but no CUDA device is available"):
        model = DreamerV3("MlpPolicy", PointReach(), device="cuda", **TEST_KWARGS)
    assert model.device.type == "cpu"
    with pytest.warns(UserWarning, match="no CUDA device is available"):
        DreamerV3.load(saved_path, env=PointReach(), device="cuda:0")


@pytest.mark.parametrize("counters, match", [
    ({"num_timesteps": -100}, "num_timesteps=-100"), ({"_n_updates": "x"}, "_n_updates='x' must be an integer"),
    ({"_episode_num": 1.5}, "_episode_num=1.5"), ({"_update_credit": -1.0}, "_update_credit=-1.0"),
])
def test_loaded_counters_are_validated(saved_path, counters, match):
    with pytest.raises((TypeError, ValueError), match=match):
        DreamerV3.load(saved_path, env=PointReach(), custom_objects=counters)


def test_load_overrides_and_custom_objects_are_validated(saved_path):
    with pytest.raises(ValueError, match="batch_size=0"):
        DreamerV3.load(saved_path, env=PointReach(), batch_size=0)
    with pytest.raises(ValueError, match=r"train_ratio=-1\.0"):
        DreamerV3.load(saved_path, env=PointReach(), custom_objects={"train_ratio": -1.0})
    with pytest.raises(TypeError, match=r"unknown overrides \['batch_szie'\]"):
        DreamerV3.load(saved_path, env=PointReach(), batch_szie=8)
    config = dataclasses.replace(DreamerV3.load(saved_path).dreamer_config, beta2=0.99)
    model = DreamerV3.load(saved_path, env=PointReach(), learning_rate=3e-4, custom_objects={"dreamer_config": config})
    assert all(g["lr"] == 3e-4 and g["beta2"] == 0.99 for g in model.policy.optimizer.param_groups)


@pytest.mark.parametrize("kwargs, match", [
    ({"total_timesteps": -5}, "total_timesteps=-5"),
    ({"total_timesteps": 2.5}, "total_timesteps=2.5 must be an integer"),
    ({"total_timesteps": 10, "log_interval": 0}, "log_interval=0"),
])
def test_bad_learn_arguments_are_refused(trained_model, kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        trained_model.learn(**kwargs)
