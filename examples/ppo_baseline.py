"""Learnability check: SB3 PPO on a Newton task on the CPU, scored like every agent here.

    OMP_NUM_THREADS=1 python examples/ppo_baseline.py --steps 1000000 --threads 1
    OMP_NUM_THREADS=1 python examples/ppo_baseline.py --task PlanetaryTraversal-v0 --steps 1000000

The envs are the examples' (``examples/tasks.make_env``: each task's ``TASK_OPTIONS`` and reward
scale), so PPO sees the tasks as the DreamerV3 runs of ``pretrain.py`` do.

Settings suit bounded thrust commands: a small initial action std (``log_std_init=-1``: std 0.37,
so early commands mostly stay in [-1, 1] instead of saturating), short rollouts per world
(16 worlds x 128 steps) and a discount of 0.98 (a 5 s horizon at 10 Hz). The policy is scored
on fresh randomised worlds with ``sb3_dreamer.evaluation.evaluate_progress`` (one 30 s episode
per world, deterministic), beside coasting (zero action) on the same worlds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from sb3_dreamer.evaluation import ProgressCallback, evaluate_progress
from tasks import DEGRADATIONS, make_env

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


def score(task: str, policy, seed: int, worlds: int) -> float:
    """Mean episode progress of ``policy`` on ``worlds`` fresh randomised worlds (one episode each)."""
    env = make_env(task, broken=False, num_envs=worlds, seed=seed, device="cpu")
    scores = evaluate_progress(policy, env, n_episodes=worlds, deterministic=True)
    env.close()
    return float(np.mean(scores))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=NEWTON_TASKS, default="OrbitalNavigation-v0")
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--worlds", type=int, default=16)
    parser.add_argument("--n-steps", type=int, default=128, help="rollout length per world")
    parser.add_argument("--log-std-init", type=float, default=-1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-worlds", type=int, default=32)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save", default=None, help="path to save the trained policy")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    env = make_env(args.task, broken=False, num_envs=args.worlds, seed=args.seed, device="cpu")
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
    ppo = score(args.task, model, eval_seed, args.eval_worlds)
    coasting = score(args.task, ZeroAction(env.action_space.shape[0]), eval_seed, args.eval_worlds)
    print(f"{args.task}: PPO progress {ppo:.3f} vs zero action {coasting:.3f} over {args.eval_worlds} worlds after "
          f"{args.steps} steps ({minutes:.1f} min, {args.threads} thread(s), {args.worlds} worlds x "
          f"{args.n_steps}-step rollouts, log_std_init {args.log_std_init})")


if __name__ == "__main__":
    main()
