"""Progress tracking, as the paper's protocol scores adaptation (``sb3_dreamer.evaluation``): the
tracker's scores, a fixed policy evaluated on fresh episodes and tracked while it acts, and the
periodic evaluation of an adapting policy."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import PeriodicEvaluation, ProgressTracker, evaluate_progress, track_progress


def test_tracker_scores_mean_progress_or_return():
    tracker = ProgressTracker(n_envs=2, control_dt=0.5)
    for step, (progress, done) in enumerate([((0.2, 1.0), (False, False)), ((0.4, 1.0), (True, False))], 1):
        infos = [{"progress": p} for p in progress]
        tracker.update(infos, np.zeros(2), np.array(done), step)
    assert tracker.metric == "progress"
    assert tracker.episodes[0].score == pytest.approx(0.3) and tracker.episodes[0].minutes == pytest.approx(1 / 60)
    # The env's own episode statistic wins over the accumulated one.
    tracker.update([{"progress": 0.0}, {"progress": 1.0, "episode": {"progress": 0.75}}], np.zeros(2),
                   np.array([False, True]), 3)
    assert tracker.scores()[-1] == 0.75

    returns = ProgressTracker(n_envs=1, control_dt=None)
    for step, reward in enumerate([1.0, 2.0, 3.0], 1):
        returns.update([{}], np.array([reward]), np.array([step == 3]), step)
    assert returns.metric == "return" and returns.scores().tolist() == [6.0] and np.isnan(returns.episodes[0].minutes)
    with pytest.raises(ValueError, match="progress"):
        returns.update([{}], np.array([np.nan]), np.array([True]), 4)


class StandStill:
    """A fixed policy that never moves the point: an episode's progress is exactly exp(-|target|)."""

    def __init__(self) -> None:
        self.targets: list[float] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.targets += [float(o[1]) for o, start in zip(obs, episode_start) if start]
        return np.zeros((len(obs), 1), np.float32), state


def test_evaluate_and_track_a_fixed_policy():
    policy = StandStill()
    scores = evaluate_progress(policy, PointReach(), n_episodes=3)
    np.testing.assert_allclose(scores, np.exp(-np.abs(policy.targets[:3])), rtol=1e-6)

    policy = StandStill()
    tracker = track_progress(policy, DummyVecEnv([PointReach] * 2), minutes=0.1)
    assert [e.steps for e in tracker.episodes] == [20, 20, 40, 40, 60, 60]
    assert tracker.episodes[-1].minutes == pytest.approx(0.1)
    # Targets are seen world by world at each episode start; the last two starts follow the last episodes.
    np.testing.assert_allclose(tracker.scores(), np.exp(-np.abs(policy.targets[:6])), rtol=1e-6)


def test_periodic_evaluation_scores_the_policy_on_schedule_and_leaves_the_run_as_it_was(trained_model, tmp_path):
    trained_model.save(tmp_path / "agent.zip")

    def adapted(callback):
        model = DreamerV3.load(tmp_path / "agent.zip", env=PointReach(), compile=False)
        model.set_random_seed(0)
        env = DummyVecEnv([PointReach])
        env.seed(0)
        model.reward_free_adapt(env, steps=120, train_ratio=64.0, callback=callback)
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    evaluation = PeriodicEvaluation(DummyVecEnv([PointReach] * 4), total_steps=120, points=4, n_episodes=4)
    with_evaluation = adapted(evaluation)
    assert [p.steps for p in evaluation.points] == [0, 30, 60, 90, 120]
    assert evaluation.points[-1].minutes == pytest.approx(120 * PointReach().control_dt / 60)
    assert all(len(p.scores) == 4 and 0.0 <= p.mean <= 1.0 for p in evaluation.points)
    np.testing.assert_array_equal(with_evaluation, adapted(None))  # its episodes draw no training noise


def test_periodic_evaluation_refuses_a_schedule_it_cannot_keep():
    with pytest.raises(ValueError, match="points"):
        PeriodicEvaluation(PointReach(), total_steps=3, points=8)
    with pytest.raises(ValueError, match="n_episodes"):
        PeriodicEvaluation(PointReach(), total_steps=100, n_episodes=0)
