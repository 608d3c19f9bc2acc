"""Reference scores of the three Newton tasks: zero action, uniform random action, the scripted
controller on the nominal and on the degraded robot, and the failure-aware reference on the
degraded robot.

    python -m experiments.task_baselines                      # 16 worlds, about 5 minutes on one CPU core
    python -m experiments.task_baselines --worlds 4           # a quick look

Every score is the mean episode progress as ``sb3_dreamer.evaluation.evaluate_progress`` scores it
(``info["episode"]["progress"]``: the mean of per-step progress for orbital navigation, the final
value for traversal and screwdriving), over ``--worlds`` randomised worlds x one episode each, in
the examples' envs (``experiments/tasks.TASK_OPTIONS``, as the agents see them; ``--option`` overrides
one). The five policies of a task run on the same worlds: each gets a fresh env with the same
seed, so the same physics draws and start states (the degraded runs add the task's failure).

The failure-aware reference is told the failure: the spacecraft re-allocates its wrench to the
nine working thrusters, the rover lifts its seized wheel off the ground with the front suspension
roll and drives on three at full speed, and the screwdriver places the bent tool's real tip. The
last lines printed are one per task: ``<task id> zero <z> random <r> scripted <s>
degraded <d> aware <a>``; ``--out`` gets the same table in Markdown. ``--returns`` prints
full-episode returns (and their mean per step) of zero, random and scripted action, and of zero
action, the scripted controller and the failure-aware reference on the degraded robot, instead:
how much the reward itself pays for doing the task, and whether it pays a failing robot less than
a still one.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from experiments.cli import non_negative_float, non_negative_int, positive_int, task_option
from experiments.scripted_rover import ScriptedRover
from experiments.scripted_screwdriver import ScriptedScrewdriver
from experiments.scripted_spacecraft import ScriptedSpacecraft
from experiments.tasks import TASK_OPTIONS
from newton_tasks import get_task_class, make_vec_env
from sb3_dreamer.dreamer import Demonstrator
from sb3_dreamer.evaluation import evaluate_progress

POLICIES = ("zero", "random", "scripted", "degraded", "aware")


class Policy:
    """The ``predict`` that ``evaluate_progress`` calls, around a function of the observations.

    ``on_reset(obs)`` runs at the first step (every world starts an episode together).
    """

    def __init__(self, act: Callable[[dict[str, np.ndarray]], np.ndarray],
                 on_reset: Callable[[dict[str, np.ndarray]], None] | None = None):
        self.act = act
        self.on_reset = on_reset

    def predict(self, obs, state=None, episode_start=None, deterministic=True) -> tuple[np.ndarray, None]:
        if self.on_reset is not None and state is None:
            self.on_reset(obs)
        return self.act(obs), True


def zero_policy(action_dim: int) -> Policy:
    return Policy(lambda obs: np.zeros((len(next(iter(obs.values()))), action_dim), np.float32))


def random_policy(action_dim: int, seed: int) -> Policy:
    rng = np.random.default_rng(seed)
    return Policy(lambda obs: rng.uniform(-1, 1, (len(next(iter(obs.values()))), action_dim)).astype(np.float32))


def scripted_policy(task_id: str, options: dict[str, Any] | None = None) -> Policy:
    """The task's scripted controller for envs made with ``options`` (the screwdriver reads their
    ``action_scale``), unaware of any failure."""
    if task_id == "OrbitalNavigation-v0":
        return Policy(ScriptedSpacecraft())
    if task_id == "PlanetaryTraversal-v0":
        return Policy(ScriptedRover())
    controller = screwdriver(options)
    return Policy(controller, on_reset=controller.reset)


def screwdriver(options: dict[str, Any] | None, **kwargs: Any) -> ScriptedScrewdriver:
    scale = (options or {}).get("action_scale")
    return ScriptedScrewdriver(**kwargs) if scale is None else ScriptedScrewdriver(action_scale=scale, **kwargs)


def aware_policy(task_id: str, options: dict[str, Any] | None = None) -> Policy:
    """The failure-aware reference of ``task_id``, told the task's failure (``TASKS``)."""
    if task_id == "PlanetaryTraversal-v0":
        return Policy(ScriptedRover(drive=1.0, lift_seized_wheel=True))
    failure = get_task_class(task_id).degradations[TASKS[task_id]["degradation"]]
    if task_id == "OrbitalNavigation-v0":
        return Policy(ScriptedSpacecraft(failed=failure.actuators))
    controller = screwdriver(options, bend=failure)
    return Policy(controller, on_reset=controller.reset)


def noisy_policy(policy: Policy, std: float, seed: int) -> Policy:
    """``policy`` with N(0, ``std``) added to its actions, clipped to the [-1, 1] action box: what
    an agent's exploration noise does to a controller."""
    rng = np.random.default_rng(seed)

    def act(obs: dict[str, np.ndarray]) -> np.ndarray:
        actions = policy.act(obs)
        return np.clip(actions + rng.normal(0.0, std, actions.shape), -1.0, 1.0).astype(np.float32)

    return Policy(act, policy.on_reset)


def demonstrator(task_id: str, options: dict[str, Any] | None = None) -> Demonstrator:
    """The scripted controller of ``task_id`` as a ``DreamerV3.learn_from_demonstrations``
    demonstrator for envs made with ``options`` (the screwdriver reads their ``action_scale``);
    the screwdriver's per-world state restarts with each world's episode."""
    if task_id not in TASKS:
        raise ValueError(f"no scripted controller for {task_id!r}; the Newton tasks have one: {sorted(TASKS)}")
    if task_id != "Screwdriving-v0":
        controller = scripted_policy(task_id).act
        return lambda obs, episode_starts: controller(obs)
    arm = screwdriver(options)

    def act(obs: dict[str, np.ndarray], episode_starts: np.ndarray) -> np.ndarray:
        if episode_starts.all():
            arm.reset(obs)
        elif episode_starts.any():
            arm.reset(obs, episode_starts)
        return arm(obs)

    return act


TASKS: dict[str, dict[str, Any]] = {
    "OrbitalNavigation-v0": {"degradation": "thruster_failure"},
    "PlanetaryTraversal-v0": {"degradation": "wheel_failure"},
    "Screwdriving-v0": {"degradation": "tool_misalignment"},
}
"""Each task's failure (the examples' task options give the scripted rover its steering angles)."""


def score(task_id: str, policy: Policy, degradation: str | None, worlds: int, seed: int,
          overrides: dict[str, Any]) -> float:
    """Mean episode progress of ``policy`` over ``worlds`` worlds x one episode."""
    env = make_vec_env(task_id, num_envs=worlds, device="cpu", seed=seed, degradation=degradation, **overrides)
    steps = env.task.config.episode_steps
    scores = evaluate_progress(policy, env, n_episodes=worlds, max_steps=steps)
    env.close()
    return float(np.mean(scores))


def episode_returns(task_id: str, policy: Policy, worlds: int, seed: int, overrides: dict[str, Any],
                    degradation: str | None = None) -> np.ndarray:
    """The return (sum of the task's rewards) of one full episode of ``policy`` in each world."""
    env = make_vec_env(task_id, num_envs=worlds, device="cpu", seed=seed, degradation=degradation, **overrides)
    obs, state, returns = env.reset(), None, np.zeros(worlds)
    for _ in range(env.task.config.episode_steps):
        actions, state = policy.predict(obs, state)
        obs, rewards, _, _ = env.step(actions)
        returns += rewards
    env.close()
    return returns


def reference_scores(task_id: str, worlds: int, seed: int, names: tuple[str, ...] = POLICIES,
                     episode_steps: int | None = None, options: dict[str, Any] | None = None) -> dict[str, float]:
    """Mean episode progress of each policy in ``names`` on the same ``worlds`` seeded worlds of the
    examples' envs; ``episode_steps`` shortens the task's episodes and ``options`` override task options."""
    failure = TASKS[task_id]["degradation"]
    overrides = {**TASK_OPTIONS.get(task_id, {}), **(options or {})}
    if episode_steps is not None:
        overrides["episode_steps"] = episode_steps
    action_dim = get_task_class(task_id).action_dim
    policies = {"zero": lambda: (zero_policy(action_dim), None),
                "random": lambda: (random_policy(action_dim, seed), None),
                "scripted": lambda: (scripted_policy(task_id, overrides), None),
                "degraded": lambda: (scripted_policy(task_id, overrides), failure),
                "aware": lambda: (aware_policy(task_id, overrides), failure)}
    scores = {}
    for name in names:
        policy, degradation = policies[name]()
        scores[name] = score(task_id, policy, degradation, worlds, seed, overrides)
    return scores


def reference_returns(task_id: str, worlds: int, seed: int, noise: tuple[float, ...] = (),
                      options: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Full-episode returns of the zero, random and scripted policies on the same seeded worlds, and
    of zero action, the scripted controller and the failure-aware reference on the degraded robot:
    what the reward, rather than progress, makes of each; ``noise`` adds the scripted controller
    with Gaussian noise of each std on its actions and ``options`` override task options."""
    action_dim = get_task_class(task_id).action_dim
    failure = TASKS[task_id]["degradation"]
    overrides = {**TASK_OPTIONS.get(task_id, {}), **(options or {})}
    policies = {"zero": (zero_policy(action_dim), None), "random": (random_policy(action_dim, seed), None),
                "scripted": (scripted_policy(task_id, overrides), None),
                "zero, degraded": (zero_policy(action_dim), failure),
                "scripted, degraded": (scripted_policy(task_id, overrides), failure),
                "aware, degraded": (aware_policy(task_id, overrides), failure)}
    policies.update({f"scripted+{std:g}": (noisy_policy(scripted_policy(task_id, overrides), std, seed), None)
                     for std in noise})
    return {name: episode_returns(task_id, policy, worlds, seed, overrides, degradation)
            for name, (policy, degradation) in policies.items()}


def markdown(results: dict[str, dict[str, float]], worlds: int) -> str:
    lines = [(f"Mean episode progress, {worlds} randomised worlds x one episode, same worlds per row "
              "(`python -m experiments.task_baselines`)."), "",
             "| task | zero action | random action | scripted, nominal | scripted, degraded "
             "| failure-aware, degraded |",
             "|---|---|---|---|---|---|"]
    for task_id, row in results.items():
        lines.append(f"| `{task_id}` | " + " | ".join(f"{row[p]:.3f}" for p in POLICIES) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--episode-steps", type=positive_int, default=None,
                        help="cut every task's episodes to this many steps (default: the examples' episodes)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--out", type=Path, default=None, help="write the table as Markdown here")
    parser.add_argument("--threads", type=positive_int, default=1)
    parser.add_argument("--returns", action="store_true",
                        help="print full-episode returns of zero, random and scripted action instead")
    parser.add_argument("--action-noise", type=non_negative_float, nargs="*", default=[], metavar="STD",
                        help="with --returns: also the scripted controller with Gaussian action noise of each std")
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="override a task option of every task run (repeatable)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.returns:
        for task_id in args.tasks:
            returns_of = reference_returns(task_id, args.worlds, args.seed, tuple(args.action_noise), dict(args.option))
            steps = {**TASK_OPTIONS.get(task_id, {}), **dict(args.option)}.get(
                "episode_steps", get_task_class(task_id).Config().episode_steps)
            for name, returns in returns_of.items():
                print(f"{task_id} {name:<20} return {returns.mean():10.3f} +- {returns.std():.3f}  "
                      f"per step {returns.mean() / steps:.3f}", flush=True)
        return
    results: dict[str, dict[str, float]] = {}
    for task_id in args.tasks:
        start = time.perf_counter()
        results[task_id] = reference_scores(task_id, args.worlds, args.seed, episode_steps=args.episode_steps,
                                            options=dict(args.option))
        print(f"{task_id}: {time.perf_counter() - start:.0f} s", flush=True)
    if args.out is not None:
        args.out.write_text(markdown(results, args.worlds))
    for task_id, row in results.items():
        print(f"{task_id} " + " ".join(f"{name} {row[name]:.3f}" for name in POLICIES))


if __name__ == "__main__":
    main()
