"""Adapt a pre-trained DreamerV3 to the broken robot, reward-free (the method) or privileged.

    python examples/adapt.py --preset quick                         # shipped PointReach checkpoint
    python examples/adapt.py --preset quick --mode privileged
    python examples/adapt.py --preset cpu --task OrbitalNavigation-v0   # shipped orbital agent
    python examples/adapt.py --preset paper --task OrbitalNavigation-v0 --checkpoint orbital.zip
    python examples/adapt.py --preset cpu --task PlanetaryTraversal-v0 --freeze none --nominal   # a control

Prints the progress of the pre-trained policy on the broken robot (zero-shot) and after adapting.
"""

from __future__ import annotations

import argparse
import pathlib
import time

from experiments.adaptation import CHECKPOINTS, MODES, adapt, load_for_adaptation
from experiments.cli import non_negative_float, non_negative_int, positive_float, positive_int
from experiments.protocol import PROTOCOLS, select_protocol
from experiments.tasks import DEGRADATIONS
from sb3_dreamer.evaluation import evaluate_progress


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), help="default: the preset's first task")
    parser.add_argument("--checkpoint", type=pathlib.Path,
                        help="pre-trained agent (default: the shipped one, examples/checkpoints/<task>.zip)")
    parser.add_argument("--mode", choices=MODES, default="reward-free")
    parser.add_argument("--minutes", type=positive_float, help="interaction time (default: the preset's)")
    parser.add_argument("--freeze",
                        help="FreezePolicy preset (default: the preset's for reward-free, all for privileged)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--policy-anchor", type=non_negative_float, default=0.0,
                        help="weight of the KL from the pre-trained actor on imagined states (default 0: none)")
    parser.add_argument("--nominal", action="store_true",
                        help="adapt on the nominal robot instead: a control for what retraining alone does")
    parser.add_argument("--episodes", type=positive_int, default=20, help="evaluation episodes before and after")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--out", type=pathlib.Path, help="save the adapted agent here")
    parser.add_argument("--progress-bar", action="store_true")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    task = args.task or protocol.tasks[0]
    model, env = load_for_adaptation(args.checkpoint or CHECKPOINTS / f"{task}.zip", task, args.seed, args.device,
                                     broken=not args.nominal)
    before = evaluate_progress(model, env, args.episodes)
    start = time.perf_counter()
    progress = adapt(model, env, protocol, args.mode, args.minutes, args.progress_bar, args.freeze, args.policy_anchor)
    elapsed = time.perf_counter() - start
    after = evaluate_progress(model, env, args.episodes)
    minutes = args.minutes or protocol.minutes
    robot = "the nominal robot" if args.nominal else DEGRADATIONS[task]
    print(f"{task} with {robot}, {args.mode} adaptation for {minutes:g} minutes "
          f"({progress.num_timesteps} steps, {elapsed:.0f} s)")
    label = "before" if args.nominal else "zero-shot"
    print(f"  {progress.tracker.metric} {label} {before.mean():.3f} +- {before.std():.3f}")
    print(f"  {progress.tracker.metric} adapted   {after.mean():.3f} +- {after.std():.3f}")
    if args.out:
        model.save(args.out)


if __name__ == "__main__":
    main()
