"""Quickstart: break a pre-trained robot, then let it adapt without any reward.

    python examples/quickstart.py                  # shipped OrbitalNavigation-v0 agent, CPU, a few minutes

Loads the shipped agent (pre-trained on the nominal spacecraft), scores it on the nominal robot
and on the broken one (thrusters 0-2 fail), adapts it reward-free for ``QUICK_MINUTES`` minutes of
interaction on one broken world, scores it again, prints a table and saves a plot of progress
against interaction time. The adaptation settings are the ``cpu`` protocol's
(``experiments/protocol.py``): the ``"anchored"`` freeze, where only the sequence model and dynamics
prior learn, from the KL of new transitions plus their reconstruction through the frozen decoder,
and the actor-critic retrains in imagination on the frozen reward head. The protocol adapts for 10
minutes; ``python -m experiments.reproduce_paper`` runs it in full, and ``python -m
experiments.quickstart --task PointReach`` runs this on the toy task.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np
import torch

from experiments.cli import non_negative_int, positive_float, positive_int
from experiments.curves import plot_adaptation
from newton_tasks import make_vec_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import ProgressCallback, evaluate_progress

TASK = "OrbitalNavigation-v0"
FAILURE = "thruster_failure"
#: The agent pre-trained on the nominal robot, shipped with the examples.
CHECKPOINT = pathlib.Path(__file__).resolve().parent / "checkpoints" / f"{TASK}.zip"
#: Minutes of interaction after the failure: short enough for a few minutes of CPU.
QUICK_MINUTES = 3.0



def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=pathlib.Path, default=CHECKPOINT,
                        help=f"pre-trained agent (default: the shipped one, examples/checkpoints/{TASK}.zip)")
    parser.add_argument("--minutes", type=positive_float, default=QUICK_MINUTES,
                        help="interaction time after the failure (default: QUICK_MINUTES)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--episodes", type=positive_int, default=10, help="evaluation episodes per score")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--plot", type=pathlib.Path, default=pathlib.Path("quickstart.png"))
    args = parser.parse_args(argv)
    if not args.checkpoint.exists():
        parser.error(f"no pre-trained agent at {args.checkpoint}: pass --checkpoint")
    torch.set_num_threads(1)  # small models are launch-bound on a CPU: more threads only spin
    sim_device = None if args.device == "auto" else args.device
    start = time.perf_counter()

    # One broken robot to adapt on: thrusters 0-2 fail, nominal physics (no domain randomisation).
    broken = make_vec_env(TASK, num_envs=1, degradation=FAILURE, randomize=False, seed=args.seed, device=sim_device)
    # Eager loops (compile=False): compiling them costs minutes on a CPU, more than a short window gains back.
    model = DreamerV3.load(args.checkpoint, env=broken, device=args.device, compile=False)
    model.set_random_seed(args.seed)

    def evaluate(failure: str | None) -> np.ndarray:
        """Progress of the deterministic policy over fresh episodes, the same ones for every agent."""
        env = make_vec_env(TASK, num_envs=1, degradation=failure, randomize=False, seed=args.seed + 1000,
                           device=sim_device)
        return evaluate_progress(model, env, args.episodes)

    scores = {"pre-trained, nominal robot": evaluate(None), "zero-shot, broken robot": evaluate(FAILURE)}
    print(f"adapting reward-free for {args.minutes:g} minutes of interaction ...")
    progress = ProgressCallback()  # records each episode's progress against interaction time
    model.reward_free_adapt(
        broken,
        minutes=args.minutes,
        train_ratio=128.0,  # replayed steps per env step (the paper: 2048)
        freeze="anchored",  # what learns: the sequence model and the dynamics prior
        world_model_lr=3e-5,
        actor_critic_lr=3e-5,
        action_noise=0.02,  # Gaussian noise on the actor's actions while interacting
        callback=progress,
        progress_bar=True,
    )
    scores["reward-free adapted, broken robot"] = evaluate(FAILURE)

    metric = progress.tracker.metric
    print(f"\n{TASK}, failure: {FAILURE}  ({args.episodes} episodes each, deterministic policy)")
    print(f"{'agent':<36}{metric:>10}{'std':>8}")
    for name, values in scores.items():
        print(f"{name:<36}{values.mean():>10.3f}{values.std():>8.3f}")
    plot_adaptation(args.plot, progress.tracker.episodes,
                    {k: scores[k] for k in ("pre-trained, nominal robot", "zero-shot, broken robot")}, args.minutes,
                    title=f"{TASK}: {FAILURE}")
    print(f"\nplot: {args.plot}   total time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
