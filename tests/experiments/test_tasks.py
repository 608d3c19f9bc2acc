"""The examples' tasks (``experiments.tasks``) and adaptation worlds (``experiments.adaptation``):
the shipped toy agent on the nominal and broken toy, the reward scaling the agents see, and the
world an agent adapts on."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.adaptation import CHECKPOINTS, adaptation_env
from experiments.tasks import ScaledReward, make_env
from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import evaluate_progress

CHECKPOINT = CHECKPOINTS / "PointReach.zip"


def test_shipped_checkpoint_reaches_and_fails_when_broken():
    """The examples start from this agent: good on the nominal robot, failing when its motor is
    reversed. Measured: 0.803 +- 0.110 and 0.149 +- 0.049 over 30 episodes (standard errors 0.020
    and 0.009), so the bounds sit 5 or more standard errors away."""
    scores = {}
    for broken in (False, True):
        env = make_env("PointReach", broken=broken, seed=1000, randomize=False)
        scores[broken] = evaluate_progress(DreamerV3.load(CHECKPOINT, env=env), env, 30).mean()
    assert scores[False] > 0.7 and scores[True] < 0.3, scores


def test_scaled_reward_multiplies_what_the_agent_sees_and_keeps_the_task_return():
    base = DummyVecEnv([PointReach, PointReach])
    scaled = ScaledReward(DummyVecEnv([PointReach, PointReach]), 750.0)
    base.seed(3), scaled.seed(3)
    base.reset(), scaled.reset()
    actions = np.zeros((2, 1), np.float32)
    for _ in range(3):
        _, reward, _, _ = base.step(actions)
        _, scaled_reward, _, _ = scaled.step(actions)
        np.testing.assert_allclose(scaled_reward, 750.0 * reward, rtol=1e-6)
    assert scaled.get_attr("control_dt")[0] == PointReach().control_dt
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="reward scale"):
            ScaledReward(base, bad)


def test_adaptation_env_is_the_broken_robot_unless_asked_for_the_nominal_one():
    for broken, gain in ((True, -0.3), (False, 0.3)):
        env = adaptation_env("PointReach", seed=0, broken=broken)
        assert env.num_envs == 1 and env.get_attr("gain")[0] == gain and not env.get_attr("randomize")[0]
