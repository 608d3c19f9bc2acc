"""What a pre-trained agent's frozen reward head says about the broken robot, beside the reward.

    python -m experiments.diagnose_reward --task PlanetaryTraversal-v0
    python -m experiments.diagnose_reward --task OrbitalNavigation-v0 --steps 300

Reward-free adaptation retrains the actor-critic in imagination on the frozen reward head, so what
it learns depends on how that head ranks behaviours on the broken robot. The shipped agent acts
(deterministically) on ``--worlds`` nominal-physics worlds of the nominal and of the broken robot,
and so does a still robot (zero action, observed by the same posterior); at every step the reward
head reads the posterior of the new observation, and its mean is printed beside the mean reward
that actually arrived (in the agent's reward units), with their mean absolute gap and the final
progress. If the head ranks the still robot above the policy on the broken robot, adaptation in
imagination learns to stop. On a Newton task both robots also run the failure-aware reference
(``aware``, ``experiments.task_baselines``): on the broken robot, how the head rates the behaviour
adaptation should find; on the nominal one, the same behaviour without the failure, a control for
whether the head misreads the behaviour or the failure.
"""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import numpy as np
import torch

from experiments.adaptation import CHECKPOINTS
from experiments.cli import non_negative_int, positive_int, task_option
from experiments.task_baselines import TASKS, aware_policy
from experiments.tasks import DEGRADATIONS, TASK_OPTIONS, make_env, observation_scaler
from sb3_dreamer import DreamerV3
from sb3_dreamer.world_model import Latent

BEHAVIOURS = ("policy", "still", "aware")
"""Who acts: the agent, zero action, or the task's failure-aware reference (``experiments.task_baselines``)."""


def reward_reading(checkpoint: pathlib.Path, task: str, broken: bool, behaviour: str, worlds: int, steps: int,
                   seed: int, options: dict[str, Any] | None = None) -> dict[str, float]:
    """Mean reward, mean reward-head prediction, their mean absolute gap and the final progress
    over ``steps`` steps of ``behaviour`` on ``worlds`` worlds, observed by the agent's posterior."""
    if behaviour not in BEHAVIOURS:
        raise ValueError(f"behaviour must be one of {BEHAVIOURS}, got {behaviour!r}")
    env = make_env(task, broken=broken, num_envs=worlds, seed=seed, randomize=False, device="cpu", **(options or {}))
    model = DreamerV3.load(checkpoint, env=env, device="cpu")
    reference = aware_policy(task, {**TASK_OPTIONS.get(task, {}), **(options or {})}) if behaviour == "aware" else None
    scaler = observation_scaler(env)
    policy = model.policy
    size = policy.model_size
    obs, state, starts = env.reset(), None, np.ones(worlds, dtype=bool)
    predicted, real, rewards = [], [], None
    for step in range(steps):
        action, state = model.predict(obs, state, starts, deterministic=True)
        latent = Latent(torch.as_tensor(state[0]), torch.as_tensor(state[1]).reshape(worlds, size.stoch, size.classes))
        if rewards is not None:
            with torch.no_grad():
                predicted.append(policy.world_model.reward_head.mean(latent.features()).numpy())
            real.append(np.where(starts, np.nan, rewards))  # a reset's first observation brings no reward
        if behaviour == "still":
            action = np.zeros_like(action)
        elif reference is not None:
            task_obs = obs if scaler is None else scaler.unscale(obs)
            action, _ = reference.predict(task_obs, None if step == 0 else True)
        if behaviour != "policy":
            state = (state[0], state[1], np.asarray(action, np.float32))  # the posterior sees the action taken
        obs, rewards, starts, infos = env.step(action)
    env.close()
    predicted, real = np.concatenate(predicted), np.concatenate(real)
    valid = ~np.isnan(real)
    return {"reward": float(real[valid].mean()), "predicted": float(predicted[valid].mean()),
            "gap": float(np.abs(predicted - real)[valid].mean()),
            "progress": float(np.mean([info["progress"] for info in infos]))}


def main(argv: list[str] | None = None) -> dict[tuple[bool, str], dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), default="PlanetaryTraversal-v0")
    parser.add_argument("--checkpoint", type=pathlib.Path, help="default: examples/checkpoints/<task>.zip")
    parser.add_argument("--worlds", type=positive_int, default=4)
    parser.add_argument("--steps", type=positive_int, default=400, help="env steps per run (within one episode)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="override a task option (repeatable): the options the agent was trained with")
    args = parser.parse_args(argv)
    checkpoint = args.checkpoint or CHECKPOINTS / f"{args.task}.zip"
    results = {}
    print(f"{args.task}: reward head of {checkpoint.name} against the reward, "
          f"{args.worlds} worlds x {args.steps} steps")
    print(f"  {'robot':28s} {'behaviour':8s} {'reward':>8s} {'head':>8s} {'|gap|':>8s} {'progress':>9s}")
    for broken in (False, True):
        for behaviour in BEHAVIOURS if args.task in TASKS else BEHAVIOURS[:2]:
            r = reward_reading(checkpoint, args.task, broken, behaviour, args.worlds, args.steps, args.seed,
                               dict(args.option))
            results[broken, behaviour] = r
            robot = DEGRADATIONS[args.task] if broken else "nominal"
            print(f"  {robot:28s} {behaviour:8s} {r['reward']:8.3f} {r['predicted']:8.3f} "
                  f"{r['gap']:8.3f} {r['progress']:9.3f}", flush=True)
    return results


if __name__ == "__main__":
    main()
