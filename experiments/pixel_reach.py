"""Learning from pixels on a CPU: ``CnnPolicy`` on :class:`~experiments.toy.PixelPointReach`.

Trains the CPU preset on a 16x16 rendering of PointReach and writes the learning curve (the
deterministic policy's progress on 10 seeded evaluation episodes every ``--every`` steps) and its
figure, with the random policy's and standing still's progress as levels::

    OMP_NUM_THREADS=1 python -m experiments.pixel_reach --steps 3000 --out docs/results/pixel_reach
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.cli import non_negative_int, positive_int
from experiments.curves import LearningCurve, evaluate_episodes, plot_curves
from experiments.toy import PixelPointReach
from sb3_dreamer import DreamerV3, presets

EVAL_EPISODES, EVAL_SEED = 10, 1000


class _Constant:
    """A policy with one fixed or uniformly random action, for the reference levels."""

    def __init__(self, action: float | None, seed: int = 0) -> None:
        self.action = action
        self.rng = np.random.default_rng(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        n = len(obs)
        actions = self.rng.uniform(-1.0, 1.0, (n, 1)) if self.action is None else np.full((n, 1), self.action)
        return actions.astype(np.float32), state


def eval_env(size: int) -> DummyVecEnv:
    return DummyVecEnv([lambda: PixelPointReach(size)] * EVAL_EPISODES)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=positive_int, default=3000)
    parser.add_argument("--every", type=positive_int, default=250)
    parser.add_argument("--size", type=positive_int, default=16, help="image side in pixels")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/results/pixel_reach"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    model = DreamerV3("CnnPolicy", PixelPointReach(args.size), seed=args.seed, buffer_size=args.steps + 100,
                      **presets.CPU)
    curve = LearningCurve(eval_env(args.size), args.out / "curve.csv", args.every, EVAL_SEED, verbose=1)
    model.learn(args.steps, callback=curve)
    levels = {name: evaluate_episodes(_Constant(action), eval_env(args.size), EVAL_SEED)[1]
              for name, action in (("standing still", 0.0), ("random actions", None))}
    print("levels (progress): " + ", ".join(f"{k} {v:.3f}" for k, v in levels.items()))
    plot_curves(args.out / "curve.png", {"CnnPolicy, CPU preset": args.out / "curve.csv"}, levels,
                f"PixelPointReach {args.size}x{args.size} from pixels only (seed {args.seed})")


if __name__ == "__main__":
    main()
