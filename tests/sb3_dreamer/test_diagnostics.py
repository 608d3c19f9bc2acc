"""World-model diagnostics: open-loop prediction against real trajectories, as functions and a callback."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.adaptation import CHECKPOINTS
from experiments.toy import PointReach
from sb3_dreamer import DreamerV3, presets
from sb3_dreamer.diagnostics import OpenLoopCallback, Trajectories, collect_trajectories, open_loop_prediction
from tests.conftest import TEST_KWARGS

CHECKPOINT = CHECKPOINTS / "PointReach.zip"
CONTEXT, HORIZON = 5, 10


class Capture(KVWriter):
    """Keeps every dump of the logger."""

    def __init__(self) -> None:
        self.dumps: list[tuple[int, dict]] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append((step, dict(key_values)))


def vec_env(n: int = 4, seed: int = 0, **kwargs) -> DummyVecEnv:
    env = DummyVecEnv([lambda: PointReach(**kwargs)] * n)
    env.seed(seed)
    return env


@pytest.fixture(scope="module")
def shipped() -> DreamerV3:
    """The shipped PointReach agent (pre-trained on the randomised toy; same spaces as the test toy)."""
    return DreamerV3.load(CHECKPOINT, env=vec_env(), device="cpu")


@pytest.fixture(scope="module")
def trajectories(shipped) -> Trajectories:
    return collect_trajectories(shipped, vec_env(), CONTEXT + HORIZON, sequences=16)


def test_trained_world_model_predicts_better_open_loop_than_an_untrained_one(shipped, trajectories):
    untrained = DreamerV3("MlpPolicy", vec_env(), seed=0, device="cpu", **presets.CPU)
    trained_result = open_loop_prediction(shipped, trajectories, CONTEXT, HORIZON)
    untrained_result = open_loop_prediction(untrained, trajectories, CONTEXT, HORIZON)
    assert trained_result.predicted["observation"].shape == (16, CONTEXT + HORIZON, 2)
    assert trained_result.error["observation"].shape == (HORIZON,)
    trained, untrained = trained_result.mean_error["observation"], untrained_result.mean_error["observation"]
    assert trained < 0.5 * untrained, f"trained {trained:.3f}, untrained {untrained:.3f}"


def test_prediction_is_deterministic_and_plots_every_key(shipped, trajectories):
    first = open_loop_prediction(shipped, trajectories, CONTEXT, HORIZON)
    second = open_loop_prediction(shipped, trajectories, CONTEXT, HORIZON)
    np.testing.assert_array_equal(first.predicted["observation"], second.predicted["observation"])
    fig = first.plot()
    assert len(fig.axes) == 2  # one panel per key, then the error per horizon


def test_callback_logs_during_learn_and_adapt_without_changing_training():
    def run(callback):
        model = DreamerV3("MlpPolicy", PointReach(), seed=0, device="cpu", **TEST_KWARGS)
        capture = Capture()
        model.set_logger(Logger(None, [capture]))
        model.learn(192, callback=callback)
        return model, capture

    callback = OpenLoopCallback(PointReach(), every=64, context=4, horizon=8, sequences=4)
    model, capture = run(callback)
    plain, _ = run(None)
    for ours, theirs in zip(model.policy.parameters(), plain.policy.parameters()):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=0)  # no random number was drawn
    assert [steps for steps, _ in callback.history] == [64, 128, 192]
    logged = [values for _, values in capture.dumps if "world_model/open_loop/observation" in values]
    assert len(logged) == 3 and "world_model/open_loop_h8/observation" in logged[0]

    adapting = OpenLoopCallback(PointReach(gain=-0.3), every=32, context=4, horizon=8, sequences=4)
    model.reward_free_adapt(vec_env(1, gain=-0.3), steps=64, train_ratio=64, callback=adapting)
    assert [steps for steps, _ in adapting.history] == [32, 64]


def test_bad_input_is_refused_with_a_clear_error(shipped, trajectories):
    with pytest.raises(ValueError, match="context \\+ horizon = 20 steps, but the trajectories have only 15"):
        open_loop_prediction(shipped, trajectories, 10, 10)
    with pytest.raises(ValueError, match="needs exactly one of eval_env"):
        OpenLoopCallback(every=10)
    with pytest.raises(ValueError, match="context=0 is out of range"):
        OpenLoopCallback(PointReach(), every=10, context=0)
    with pytest.raises(RuntimeError, match="episodes shorter than 30 steps"):
        collect_trajectories(shipped, vec_env(1, episode_length=20), 30, 1, max_steps=200)
