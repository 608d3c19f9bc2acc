"""Train DreamerV3 on a Gymnasium task and report the mean evaluation return.

    python examples/train_gym.py --env Pendulum-v1 --steps 30000 --size size1m --train-ratio 512
    python examples/train_gym.py --env CartPole-v1 --steps 30000 --size size1m --train-ratio 512
    python examples/train_gym.py --env Pendulum-v1 --preset cpu --steps 20000   # laptop CPU
    python examples/train_gym.py --env Pendulum-v1 --preset cpu --steps 15000 --compile   # CPU, compiled loops
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import torch
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from experiments.cli import non_negative_int, positive_float, positive_int
from sb3_dreamer import DreamerV3, presets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--steps", type=positive_int, default=30_000)
    parser.add_argument("--preset", choices=["paper", "cpu"], default="paper")
    parser.add_argument("--size", default=None, help="override the preset's model size")
    parser.add_argument("--train-ratio", type=positive_float, default=512.0)
    parser.add_argument("--learning-rate", type=positive_float, default=None)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--eval-episodes", type=positive_int, default=10)
    parser.add_argument("--save", default=None, help="path to save the trained model")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads on CPU")
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                        help="torch.compile the update's loops (default: on CUDA only)")
    parser.add_argument("--progress-bar", action="store_true", help="show a progress bar while training")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    kwargs = dict(presets.PAPER if args.preset == "paper" else presets.CPU)
    kwargs["train_ratio"] = args.train_ratio
    if args.size:
        kwargs["size"] = args.size
    if args.learning_rate:
        kwargs["learning_rate"] = args.learning_rate
    # The replay is allocated up front: no more than the run can fill (a record per step and per
    # episode end), so that the paper preset's 5 M steps (13 GiB at size1m) fit a short CPU run.
    kwargs["buffer_size"] = min(kwargs.get("buffer_size", 1_000_000), 2 * args.steps)
    model = DreamerV3("MlpPolicy", gym.make(args.env), device=args.device, seed=args.seed, verbose=1,
                      compile=args.compile, **kwargs)
    start = time.perf_counter()
    model.learn(args.steps, log_interval=10, progress_bar=args.progress_bar)
    minutes = (time.perf_counter() - start) / 60
    mean, std = evaluate_policy(model, Monitor(gym.make(args.env)), n_eval_episodes=args.eval_episodes,
                                deterministic=True)
    device = torch.cuda.get_device_name() if model.device.type == "cuda" else "cpu"
    print(f"{args.env}: mean return {mean:.1f} +- {std:.1f} over {args.eval_episodes} episodes after "
          f"{args.steps} steps ({model._n_updates} updates, {minutes:.1f} min on {device}; "
          f"size {kwargs['size']}, train_ratio {args.train_ratio})")
    if args.save:
        model.save(args.save)


if __name__ == "__main__":
    main()
