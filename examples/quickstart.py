"""Quickstart: break a pre-trained robot, then let it adapt without any reward.

    python examples/quickstart.py                  # shipped OrbitalNavigation-v0 agent, CPU, under 10 minutes

Loads the shipped agent (pre-trained on the nominal spacecraft), fails thrusters 0-2, and adapts it
for ``QUICK_MINUTES`` minutes of interaction on one broken world, twice from the same start:
reward-free with the paper's freeze (only the sequence model and the dynamics prior learn, from the
KL of new transitions; the actor-critic retrains in imagination on the frozen reward head), then
with rewards (the privileged baseline: the whole world model learns, rewards included), which runs
at the same time in a second process. Each is scored by its deterministic policy on the same fresh
episodes of the broken robot at the start and every ``QUICK_MINUTES / EVALUATIONS`` minutes; the
table and the figure put both beside the agent's level on the nominal and on the broken robot.

The task, the freeze and the window are where the 60-minute comparison measured reward-free
adaptation's largest gain (``docs/results/paper_comparison.md``); the same comparison measures how it
decays later, which ``python -m experiments.reproduce_paper --preset cpu`` runs in full.
"""

from __future__ import annotations

import argparse
import multiprocessing
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch

from experiments.cli import non_negative_int, positive_float, positive_int
from experiments.curves import plot_evaluations
from newton_tasks import make_vec_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import steps_for
from sb3_dreamer.evaluation import EvaluationPoint, PeriodicEvaluation, evaluate_progress

TASK = "OrbitalNavigation-v0"
FAILURE = "thruster_failure"
#: The agent pre-trained on the nominal robot, shipped with the examples.
CHECKPOINT = pathlib.Path(__file__).resolve().parent / "checkpoints" / f"{TASK}.zip"
#: Minutes of interaction after the failure: the comparison's first evaluation of its 60-minute window.
QUICK_MINUTES = 7.5
#: Evaluations of each adapting agent after its start.
EVALUATIONS = 3
#: The adaptation settings of the ``cpu`` protocol (``experiments/protocol.py``), for both agents.
TRAIN_RATIO = 128.0  # replayed steps per env step (the paper: 2048)
LEARNING_RATE = 3e-5  # world model and actor-critic: a tenth of pre-training's, as in the paper
ACTION_NOISE = 0.02  # Gaussian noise on the actor's actions while interacting
#: The adapting agents: the method (never reads a reward) and the privileged baseline.
REWARD_FREE = "reward-free, the paper's freeze"
PRIVILEGED = "privileged (rewards, all trainable)"


def broken_world(args: argparse.Namespace):
    """The one broken robot adapted on: thrusters 0-2 fail, nominal physics (no domain randomisation)."""
    return make_vec_env(TASK, num_envs=1, degradation=FAILURE, randomize=False, seed=args.seed, device=sim_device(args))


def evaluation_worlds(args: argparse.Namespace, failure: str | None):
    """Fresh worlds, one per evaluation episode: the same episodes for every agent and every score."""
    return make_vec_env(TASK, num_envs=args.episodes, degradation=failure, randomize=False, seed=args.seed + 1000,
                        device=sim_device(args))


def sim_device(args: argparse.Namespace) -> str | None:
    return None if args.device == "auto" else args.device


def pre_trained(args: argparse.Namespace, env) -> DreamerV3:
    """The shipped agent on ``env``, seeded. Eager loops (compile=False): compiling them costs minutes
    on a CPU, more than a short window gains back. Adapting fills a replay of its own, sized to the
    window, so the pre-training replay is loaded small (1 M steps take 3 GB)."""
    torch.set_num_threads(1)  # small models are launch-bound on a CPU: more threads only spin
    model = DreamerV3.load(args.checkpoint, env=env, device=args.device, compile=False, buffer_size=100_000)
    model.set_random_seed(args.seed)
    return model


def levels(args: argparse.Namespace) -> dict[str, np.ndarray]:
    """The pre-trained agent's progress on the nominal and on the broken robot: the levels adaptation
    starts from and aims at."""
    model = pre_trained(args, broken_world(args))
    return {"pre-trained, nominal robot": evaluate_progress(model, evaluation_worlds(args, None), args.episodes),
            "zero-shot, broken robot": evaluate_progress(model, evaluation_worlds(args, FAILURE), args.episodes)}


def adapt_and_evaluate(agent: str, args: argparse.Namespace, progress_bar: bool) -> list[EvaluationPoint]:
    """Adapt the pre-trained agent on a broken world as ``agent`` for ``args.minutes``; its evaluations."""
    broken = broken_world(args)
    model = pre_trained(args, broken)
    evaluation = PeriodicEvaluation(evaluation_worlds(args, FAILURE), steps_for(broken, args.minutes, None),
                                    EVALUATIONS, args.episodes)
    settings = dict(minutes=args.minutes, train_ratio=TRAIN_RATIO, world_model_lr=LEARNING_RATE,
                    actor_critic_lr=LEARNING_RATE, action_noise=ACTION_NOISE, callback=evaluation,
                    progress_bar=progress_bar)
    if agent == REWARD_FREE:
        # The method: only the sequence model and the dynamics prior learn, from the KL; no reward is read.
        model.reward_free_adapt(broken, freeze="dynamics", **settings)
    else:
        model.adapt(broken, freeze="all", **settings)
    return evaluation.points


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=pathlib.Path, default=CHECKPOINT,
                        help=f"pre-trained agent (default: the shipped one, examples/checkpoints/{TASK}.zip)")
    parser.add_argument("--minutes", type=positive_float, default=QUICK_MINUTES,
                        help="interaction time after the failure (default: QUICK_MINUTES)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--episodes", type=positive_int, default=20, help="evaluation episodes per score")
    parser.add_argument("--no-privileged", dest="privileged", action="store_false",
                        help="skip the privileged baseline (one process instead of two)")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--plot", type=pathlib.Path, default=pathlib.Path("quickstart.png"))
    args = parser.parse_args(argv)
    if not args.checkpoint.exists():
        parser.error(f"no pre-trained agent at {args.checkpoint}: pass --checkpoint")
    start = time.perf_counter()

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        privileged = pool.submit(adapt_and_evaluate, PRIVILEGED, args, False) if args.privileged else None
        scores = levels(args)
        print(f"adapting for {args.minutes:g} minutes of interaction: reward-free here"
              + (", with rewards in a second process ..." if privileged else " ..."))
        curves = {REWARD_FREE: adapt_and_evaluate(REWARD_FREE, args, progress_bar=True)}
        if privileged is not None:
            curves[PRIVILEGED] = privileged.result()

    print(f"\n{TASK}, failure: {FAILURE}  ({args.episodes} episodes each, deterministic policy)")
    print(f"{'agent':<48}{'progress':>10}{'std':>8}")
    rows = {**scores, **{f"{name}, {args.minutes:g} min": np.array(points[-1].scores)
                         for name, points in curves.items()}}
    for name, values in rows.items():
        print(f"{name:<48}{values.mean():>10.3f}{values.std():>8.3f}")
    plot_evaluations(args.plot, curves, {name: float(values.mean()) for name, values in scores.items()}, args.minutes,
                     title=f"{TASK}: {FAILURE}")
    print(f"\nplot: {args.plot}   total time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
