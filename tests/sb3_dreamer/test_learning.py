"""Learning, asserted by score: the CPU preset solves a task that a random policy cannot."""

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3, presets


def _random_return(episodes: int = 20) -> float:
    env = PointReach()
    env.action_space.seed(0)
    returns = []
    for episode in range(episodes):
        env.reset(seed=1000 + episode)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


@pytest.mark.slow
def test_cpu_preset_learns_point_reach():
    # Random actions score about -10 (the point drifts around the start while the target sits
    # anywhere in [-1, 1]); moving straight to the target and staying scores about -2.
    random_return = _random_return()
    assert random_return < -7.0
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **presets.CPU)
    model.learn(1_500)
    mean_return, _ = evaluate_policy(model, Monitor(PointReach()), n_eval_episodes=20, deterministic=True)
    assert mean_return > -5.0, f"mean return {mean_return:.2f} (random: {random_return:.2f})"
