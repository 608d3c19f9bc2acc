"""The pre-trained Newton-task agents in ``examples/checkpoints``: they load into today's task
and, on its nominal robot, score above doing nothing."""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import pytest

from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import evaluate_progress

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES))
from task_baselines import TASKS, reference_scores  # noqa: E402

from newton_tasks import make_vec_env  # noqa: E402

WORLDS, SEED = 4, 2024
SHIPPED = [task for task in TASKS if (EXAMPLES / "checkpoints" / f"{task}.zip").exists()]


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_agent_beats_zero_action_on_the_nominal_robot(task):
    env = make_vec_env(task, num_envs=WORLDS, device="cpu", seed=SEED)
    model = DreamerV3.load(EXAMPLES / "checkpoints" / f"{task}.zip", env=env, device="cpu")  # checks the spaces
    assert model.observation_space == env.observation_space and model.action_space == env.action_space
    agent = float(np.mean(evaluate_progress(model, env, n_episodes=WORLDS, deterministic=True)))
    zero = reference_scores(task, WORLDS, SEED, names=("zero",))["zero"]
    assert agent > zero + 0.05, f"{task}: agent {agent:.3f}, zero action {zero:.3f}"
