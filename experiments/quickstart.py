"""The quickstart on any task of the examples: the toy ``PointReach`` too, and pre-training first.

    python -m experiments.quickstart --task PointReach      # the toy, with its shipped agent
    python -m experiments.quickstart --task PointReach --from-scratch   # pre-train the toy first (~5 min)
    python -m experiments.quickstart                        # the shipped orbital agent, 3 minutes

Scores the pre-trained agent on the nominal and on the broken robot (for orbital navigation the
thrusters 0-2 fail; for the toy its motor is reversed), adapts it reward-free with the protocol's
freeze (both protocols use ``"anchored"``: only the sequence model and dynamics prior learn, from
the KL of new transitions plus their reconstruction through the frozen decoder; the actor-critic
retrains in imagination on the frozen reward head), scores it again, prints a table and saves a
plot of progress against interaction time. The window is short (``QUICK_MINUTES``) so that the whole
run takes a few minutes on a 2-core CPU; ``python -m experiments.reproduce_paper`` runs the full
protocol. ``examples/quickstart.py``, the user-facing one, runs the comparison's reward-free agent
(the paper's freeze) beside the privileged one on orbital navigation, with the library calls
written out.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np

from experiments.adaptation import CHECKPOINTS, adapt, evaluation_env, load_for_adaptation
from experiments.cli import non_negative_int, positive_float, positive_int
from experiments.curves import plot_adaptation
from experiments.pretraining import pretrain
from experiments.protocol import PROTOCOLS, select_protocol
from experiments.tasks import DEGRADATIONS
from sb3_dreamer.evaluation import evaluate_progress

#: The quickstart's interaction window per protocol, in minutes: short enough for a few minutes of CPU.
QUICK_MINUTES = {"quick": 1.0, "cpu": 3.0, "paper": 60.0}



def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), default="OrbitalNavigation-v0")
    parser.add_argument("--preset", choices=sorted(PROTOCOLS),
                        help="default: quick for PointReach, cpu for the Newton tasks")
    parser.add_argument("--checkpoint", type=pathlib.Path,
                        help="pre-trained agent (default: the shipped one, examples/checkpoints/<task>.zip)")
    parser.add_argument("--from-scratch", action="store_true", help="pre-train instead of loading a checkpoint")
    parser.add_argument("--minutes", type=positive_float,
                        help="interaction time after the failure (default: QUICK_MINUTES)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--episodes", type=positive_int, default=10, help="evaluation episodes per score")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--plot", type=pathlib.Path, default=pathlib.Path("quickstart.png"))
    args = parser.parse_args(argv)

    task = args.task
    preset = args.preset or ("quick" if task == "PointReach" else "cpu")
    protocol = select_protocol(preset)
    minutes = QUICK_MINUTES[preset] if args.minutes is None else args.minutes
    start = time.perf_counter()
    checkpoint = args.checkpoint or CHECKPOINTS / f"{task}.zip"
    if args.from_scratch:
        checkpoint = pathlib.Path("quickstart_pretrained.zip")
        print(f"pre-training on the nominal {task} for {protocol.pretrain_steps} steps ...")
        pretrain(protocol, task, protocol.pretrain_steps, protocol.pretrain_envs, args.seed,
                 device=args.device).save(checkpoint)
    elif not checkpoint.exists():
        parser.error(f"no pre-trained agent at {checkpoint}: pass --checkpoint, or --from-scratch to make one")
    # Eager loops: compiling them costs minutes on a CPU, more than a short window gains back.
    model, broken = load_for_adaptation(checkpoint, task, args.seed, args.device, compile=False)

    def evaluate(broken_robot: bool) -> np.ndarray:
        return evaluate_progress(model, evaluation_env(task, broken_robot, args.seed, args.device), args.episodes)

    scores = {"pre-trained, nominal robot": evaluate(False), "zero-shot, broken robot": evaluate(True)}
    print(f"adapting reward-free for {minutes:g} minutes of interaction ...")
    progress = adapt(model, broken, protocol, "reward-free", minutes)
    scores["reward-free adapted, broken robot"] = evaluate(True)

    metric = progress.tracker.metric
    print(f"\n{task}, failure: {DEGRADATIONS[task]}  ({args.episodes} episodes each, deterministic policy)")
    print(f"{'agent':<36}{metric:>10}{'std':>8}")
    for name, values in scores.items():
        print(f"{name:<36}{values.mean():>10.3f}{values.std():>8.3f}")
    plot_adaptation(args.plot, progress.tracker.episodes,
                    {k: scores[k] for k in ("pre-trained, nominal robot", "zero-shot, broken robot")}, minutes,
                    title=f"{task}: {DEGRADATIONS[task]}")
    print(f"\nplot: {args.plot}   total time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
