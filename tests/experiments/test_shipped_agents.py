"""The pre-trained Newton-task agents in ``examples/checkpoints``: they load into today's task,
score above doing nothing on its nominal robot, and adapt reward-free on the broken one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from experiments.adaptation import CHECKPOINTS
from experiments.task_baselines import TASKS, reference_scores
from experiments.tasks import make_env
from newton_tasks import make_vec_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import FreezePolicy, UpdateCounter
from sb3_dreamer.evaluation import evaluate_progress
from tests.sb3_dreamer.test_adaptation import PoisonedRewards

WORLDS, SEED = 4, 2024
SHIPPED = [task for task in TASKS if (CHECKPOINTS / f"{task}.zip").exists()]


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_agent_beats_zero_action_on_the_nominal_robot(task):
    env = make_env(task, broken=False, num_envs=WORLDS, seed=SEED, device="cpu")  # the examples' task options
    model = DreamerV3.load(CHECKPOINTS / f"{task}.zip", env=env, device="cpu")  # checks the spaces
    assert model.observation_space == env.observation_space and model.action_space == env.action_space
    agent = float(np.mean(evaluate_progress(model, env, n_episodes=WORLDS, deterministic=True)))
    zero = reference_scores(task, WORLDS, SEED, names=("zero",))["zero"]
    assert agent > zero + 0.05, f"{task}: agent {agent:.3f}, zero action {zero:.3f}"


@pytest.mark.skipif("OrbitalNavigation-v0" not in SHIPPED, reason="no shipped OrbitalNavigation-v0 agent")
def test_reward_free_adaptation_of_the_shipped_orbital_agent_reads_no_reward_and_keeps_frozen_parts():
    """The quickstart's path on the real task: the shipped agent adapts on ``thruster_failure``
    with rewards that raise if read; only the paper's two parts move, the rest stays bit-identical."""
    env = PoisonedRewards(make_vec_env("OrbitalNavigation-v0", num_envs=1, device="cpu", seed=SEED, randomize=False,
                                       degradation="thruster_failure"), raising=True)
    model = DreamerV3.load(CHECKPOINTS / "OrbitalNavigation-v0.zip", env=env, device="cpu",
                           compile=False, buffer_size=1_000)
    freeze = FreezePolicy.preset("dynamics")
    wm = model.policy.world_model
    before = {n: p.detach().clone() for n, p in wm.named_parameters()}
    # Updates start with the first full sequence (33 steps), then one per step at this ratio.
    updates = UpdateCounter()
    model.reward_free_adapt(env, steps=41, train_ratio=256.0, world_model_lr=3e-5, freeze=freeze, callback=updates)

    assert updates.updates >= 8 and "reward" not in model.adaptation_replay.data
    for name, value in wm.named_parameters():
        assert torch.isfinite(value).all(), name
        trainable = any(name.startswith(f"{part}.") for part in freeze.trainable)
        assert trainable or torch.equal(value, before[name]), f"frozen {name} changed"
    for part in freeze.trainable:
        moved = [not torch.equal(p, before[f"{part}.{n}"]) for n, p in wm.get_submodule(part).named_parameters()]
        assert any(moved), part
