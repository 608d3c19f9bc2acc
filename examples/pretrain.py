"""Pre-train DreamerV3 on the nominal robot (domain-randomised worlds for the Newton tasks).

    python examples/pretrain.py --preset quick                      # PointReach, CPU, ~5 minutes
    python examples/pretrain.py --preset paper --task OrbitalNavigation-v0 --device cuda
    torchrun --nproc_per_node=4 examples/pretrain.py --preset paper --task OrbitalNavigation-v0

Under torchrun each GPU steps ``--envs / N`` worlds and the update is data-parallel
(``sb3_dreamer.distributed``); ``--steps``, ``--envs`` and the batch keep their single-GPU meaning.

With ``--checkpoint-every N`` the run saves a complete checkpoint (model, optimiser, return
statistics and counters; the replay too with ``--checkpoint-replay``) every N steps into
``--run-dir``, and ``--resume`` continues a killed run from its newest complete checkpoint:

    python examples/pretrain.py --preset quick --checkpoint-every 500 --checkpoint-replay
    python examples/pretrain.py --preset quick --checkpoint-every 500 --checkpoint-replay --resume

With ``--eval-every N`` rank 0 scores the deterministic policy every N steps on ``--eval-worlds``
fresh seeded worlds (one episode each) and appends a row to ``<run-dir>/curve.csv`` (also logged to
TensorBoard as ``curve/*``); at the end ``<out>_curve.png`` plots it against env steps and wall time
with the task's zero-action, random-action and scripted-controller levels on the same worlds.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import torch.distributed as dist

from experiments.cli import non_negative_int, positive_int, task_option
from experiments.curves import plot_curves
from experiments.pretraining import is_main_rank, learning_curve, pretrain, reference_levels
from experiments.protocol import PROTOCOLS, select_protocol
from experiments.tasks import DEGRADATIONS
from sb3_dreamer.checkpoint import RunFolder


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), help="default: the preset's first task")
    parser.add_argument("--steps", type=positive_int, help="env steps over all worlds (default: the preset's)")
    parser.add_argument("--envs", type=positive_int, help="parallel worlds (default: the preset's)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("pretrained"), help="checkpoint path (.zip)")
    parser.add_argument("--tensorboard-log", help="TensorBoard log directory")
    parser.add_argument("--progress-bar", action="store_true")
    parser.add_argument("--checkpoint-every", type=non_negative_int, default=0, metavar="N",
                        help="save a checkpoint every N env steps (over all worlds) into --run-dir; 0: never")
    parser.add_argument("--checkpoint-replay", action="store_true",
                        help="include the replay in checkpoints (one device only), so a resumed run keeps its data")
    parser.add_argument("--run-dir", type=pathlib.Path, help="checkpoint folder (default: <out>_run beside --out)")
    parser.add_argument("--resume", action="store_true",
                        help="continue from the newest complete checkpoint in --run-dir")
    parser.add_argument("--init", type=pathlib.Path, help="start from this saved model (.zip) instead of a new one")
    parser.add_argument("--eval-every", type=non_negative_int, default=0, metavar="N",
                        help="score the deterministic policy every N env steps into <run-dir>/curve.csv; 0: never")
    parser.add_argument("--eval-worlds", type=positive_int, default=16, help="evaluation worlds, one episode each")
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="override a task option for training and evaluation "
                             "(repeatable; part of the run's settings)")
    args = parser.parse_args(argv)
    if args.run_dir is None:
        args.run_dir = args.out.parent / f"{args.out.stem}_run"
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    protocol = select_protocol(args.preset)
    task = args.task or protocol.tasks[0]
    steps = protocol.pretrain_steps if args.steps is None else args.steps
    run = RunFolder(args.run_dir) if args.checkpoint_every or args.resume else None
    curve = None
    if args.eval_every and is_main_rank():
        curve = learning_curve(task, args.run_dir, args.eval_every, args.eval_worlds,
                               resume=args.resume or args.init is not None, options=dict(args.option))
    start = time.perf_counter()
    model = pretrain(protocol, task, steps, protocol.pretrain_envs if args.envs is None else args.envs, args.seed,
                     device=args.device, tensorboard_log=args.tensorboard_log, progress_bar=args.progress_bar,
                     run=run, checkpoint_every=args.checkpoint_every, checkpoint_replay=args.checkpoint_replay,
                     resume_run=args.resume, callbacks=[curve] if curve else None, init=args.init,
                     options=dict(args.option))
    model.save(args.out)  # rank 0 writes; the other ranks' save is a no-op
    if model.rank == 0:
        print(f"pre-trained on {task} for {steps} steps in {time.perf_counter() - start:.0f} s -> {args.out}")
    if curve is not None:
        png = args.out.parent / f"{args.out.stem}_curve.png"
        plot_curves(png, {f"DreamerV3, {args.preset} preset": curve.path},
                    reference_levels(task, args.eval_worlds, dict(args.option)),
                    title=f"{task}: pre-training on randomised worlds")
        print(f"learning curve -> {curve.path}, {png}")
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
