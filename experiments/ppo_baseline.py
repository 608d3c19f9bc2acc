"""Learnability check and failure-aware reference: SB3 PPO on a Newton task on the CPU, scored like
every agent here, on the nominal and on the broken robot.

    OMP_NUM_THREADS=1 python -m experiments.ppo_baseline --steps 1000000 --threads 1
    OMP_NUM_THREADS=1 python -m experiments.ppo_baseline --task PlanetaryTraversal-v0 --steps 1000000
    OMP_NUM_THREADS=1 python -m experiments.ppo_baseline --broken --option "target_step=(0.005, 0.02)"

The envs are the examples' (``experiments/tasks.make_env``: each task's ``TASK_OPTIONS`` and reward
scale), so PPO sees the tasks as the DreamerV3 runs of ``pretrain.py`` do; ``--option KEY=VALUE``
overrides a task option (the value is a Python literal). ``--broken`` trains on the robot with the
task's failure: the failure-aware reference, which shows whether the failure can be recovered.

Settings suit bounded thrust commands: a small initial action std (``log_std_init=-1``: std 0.37,
so early commands mostly stay in [-1, 1] instead of saturating), short rollouts per world
(16 worlds x 128 steps) and a discount of 0.98 (a 5 s horizon at 10 Hz). The policy is scored
on fresh randomised worlds with ``sb3_dreamer.evaluation.evaluate_progress`` (one episode per
world, deterministic), nominal and broken, beside zero action on the same worlds; ``--csv``
appends the scores as one row.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from experiments.cli import non_negative_int, positive_int, task_option
from experiments.tasks import DEGRADATIONS, make_env
from sb3_dreamer.evaluation import ProgressCallback, evaluate_progress

NEWTON_TASKS = [task for task in DEGRADATIONS if task != "PointReach"]


class ZeroAction:
    """The zero action in every world: the spacecraft coasts, the rover parks, the arm holds still."""

    def __init__(self, action_dim: int):
        self.action_dim = action_dim

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        n = len(next(iter(obs.values())))
        return np.zeros((n, self.action_dim), dtype=np.float32), None


class PrintProgress(BaseCallback):
    """Print the mean progress of the training episodes finished since the last print."""

    def __init__(self, tracker_callback: ProgressCallback, every: int):
        super().__init__()
        self.tracker_callback = tracker_callback
        self.every = every
        self.printed = 0
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps // self.every > self.printed // self.every:
            episodes = self.tracker_callback.tracker.episodes
            recent = [e.score for e in episodes[-32:]]
            minutes = (time.perf_counter() - self.start) / 60
            print(f"steps {self.num_timesteps:>9d}  {minutes:6.1f} min  training progress "
                  f"{np.mean(recent) if recent else float('nan'):.3f}", flush=True)
            self.printed = self.num_timesteps
        return True


def score(task: str, policy, seed: int, worlds: int, broken: bool, options: dict) -> float:
    """Mean episode progress of ``policy`` on ``worlds`` fresh randomised worlds (one episode each)."""
    env = make_env(task, broken=broken, num_envs=worlds, seed=seed, device="cpu", **options)
    scores = evaluate_progress(policy, env, n_episodes=worlds, deterministic=True)
    env.close()
    return float(np.mean(scores))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=NEWTON_TASKS, default="OrbitalNavigation-v0")
    parser.add_argument("--steps", type=positive_int, default=1_000_000)
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--n-steps", type=positive_int, default=128, help="rollout length per world")
    parser.add_argument("--log-std-init", type=float, default=-1.0)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--eval-worlds", type=positive_int, default=32)
    parser.add_argument("--threads", type=positive_int, default=1)
    parser.add_argument("--broken", action="store_true", help="train on the robot with the task's failure")
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="override a task option (repeatable)")
    parser.add_argument("--save", default=None, help="path to save the trained policy")
    parser.add_argument("--csv", type=pathlib.Path, default=None, help="append the scores to this CSV")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    options = dict(args.option)

    env = make_env(args.task, broken=args.broken, num_envs=args.worlds, seed=args.seed, device="cpu", **options)
    model = PPO("MultiInputPolicy", env, n_steps=args.n_steps, batch_size=512, n_epochs=10, gamma=0.98,
                gae_lambda=0.95, learning_rate=3e-4, clip_range=0.2, ent_coef=0.0, seed=args.seed,
                policy_kwargs=dict(log_std_init=args.log_std_init, net_arch=[128, 128]), device="cpu")
    progress = ProgressCallback()
    start = time.perf_counter()
    model.learn(args.steps, callback=[progress, PrintProgress(progress, every=50_000)])
    minutes = (time.perf_counter() - start) / 60
    if args.save:
        model.save(args.save)
    eval_seed = 10_000 + args.seed
    zero = ZeroAction(env.action_space.shape[0])
    row = {"task": args.task, "options": repr(options), "trained_on": "broken" if args.broken else "nominal",
           "seed": args.seed, "steps": args.steps, "eval_worlds": args.eval_worlds, "minutes": round(minutes, 1)}
    for robot, broken in (("nominal", False), ("broken", True)):
        row[f"ppo_{robot}"] = round(score(args.task, model, eval_seed, args.eval_worlds, broken, options), 4)
        row[f"zero_{robot}"] = round(score(args.task, zero, eval_seed, args.eval_worlds, broken, options), 4)
    print(f"{args.task} {options or ''}: PPO trained on the {row['trained_on']} robot scores "
          f"{row['ppo_nominal']:.3f} nominal, {row['ppo_broken']:.3f} broken (zero action {row['zero_nominal']:.3f} / "
          f"{row['zero_broken']:.3f}) over {args.eval_worlds} fresh worlds after {args.steps} steps "
          f"({minutes:.1f} min, {args.threads} thread(s), {args.worlds} worlds x {args.n_steps}-step rollouts)")
    if args.csv:
        new = not args.csv.exists()
        with args.csv.open("a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
    return row


if __name__ == "__main__":
    main()
