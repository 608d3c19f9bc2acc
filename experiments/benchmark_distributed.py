"""Scaling of data-parallel DreamerV3 over 1, 2, 4 ... GPUs of one host (torchrun, NCCL).

For each GPU count the script launches ``torchrun --standalone --nproc_per_node=N`` on itself;
every rank steps its own ``--worlds`` Newton worlds and samples ``--batch-per-gpu`` sequences,
so the global batch grows with N (weak scaling) and the train ratio keeps its meaning. Measured:

- synchronous updates/s and replayed steps/s of ``model.train`` alone (all-reduce included);
- env steps/s and updates/s of the whole ``learn`` loop (acting, env, updates at ``--train-ratio``);
- efficiency: the N-GPU throughput divided by N times the 1-GPU throughput.

    python -m experiments.benchmark_distributed --gpus 1 2 4
    python -m experiments.benchmark_distributed --device cpu --gpus 1 2 --worlds 4 --size debug \\
        --batch-per-gpu 4 --batch-length 16 --env-steps 64 --updates 4   # gloo smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.distributed as dist
from gymnasium import spaces

from experiments.cli import non_negative_int, positive_float, positive_int
from newton_tasks import make_vec_env
from sb3_dreamer.distributed import DataParallelDreamerV3, init_distributed


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    if dist.is_initialized():
        dist.barrier()


def worker(args: argparse.Namespace) -> None:
    """One rank: build env and model, warm up, time ``train`` and ``learn``; rank 0 writes JSON."""
    context = init_distributed(args.device)
    if context.device.type == "cpu":
        torch.set_num_threads(1)
    env = make_vec_env(args.task, num_envs=args.worlds, device=context.device, seed=args.seed + context.rank)
    policy = "MultiInputPolicy" if isinstance(env.observation_space, spaces.Dict) else "MlpPolicy"
    model = DataParallelDreamerV3(
        policy, env, size=args.size, batch_size=args.batch_per_gpu * context.world_size,
        batch_length=args.batch_length, train_ratio=args.train_ratio, learning_starts=0,
        buffer_size=context.world_size * args.worlds * (args.batch_length + 1) * 4,
        cuda_graph=False if args.no_cuda_graph else None, seed=args.seed, device=context.device,
    )
    global_envs = context.world_size * args.worlds
    # Warm-up: fill every stream past one sequence, capture the update graph, compile kernels.
    model.learn(global_envs * (args.batch_length + 2))
    model.train(3)

    _sync(context.device)
    start = time.perf_counter()
    model.train(args.updates)
    _sync(context.device)
    train_seconds = time.perf_counter() - start

    updates_before = model._n_updates
    start = time.perf_counter()
    model.learn(args.env_steps * global_envs, reset_num_timesteps=False)
    _sync(context.device)
    learn_seconds = time.perf_counter() - start

    if context.is_main:
        name = torch.cuda.get_device_name(context.device) if context.device.type == "cuda" else platform.processor()
        result = {
            "gpus": context.world_size,
            "hardware": f"{name or 'cpu'}; torch {torch.__version__}",
            "global_batch": model.batch_size,
            "cuda_graph": model._updater.cuda_graph,
            "train_updates_per_s": args.updates / train_seconds,
            "replayed_steps_per_s": args.updates * model.batch_size * model.batch_length / train_seconds,
            "learn_env_steps_per_s": args.env_steps * global_envs / learn_seconds,
            "learn_updates_per_s": (model._n_updates - updates_before) / learn_seconds,
        }
        Path(args.result).write_text(json.dumps(result))
    if dist.is_initialized():
        dist.destroy_process_group()


def launch(args: argparse.Namespace, argv: list[str]) -> None:
    """Run the worker under torchrun for each GPU count and print the scaling table."""
    if args.device != "cpu":
        available = torch.cuda.device_count()
        too_many = [n for n in args.gpus if n > available]
        if too_many:
            raise SystemExit(f"asked for {too_many} GPUs but this host has {available}")
    env = dict(os.environ, NCCL_NVLS_ENABLE="0")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in args.gpus:
            result = Path(folder) / f"gpus{n}.json"
            command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={n}",
                       __file__, "--worker", "--result", str(result), *argv]
            subprocess.run(command, env=env, check=True)
            rows.append(json.loads(result.read_text()))
    base = rows[0]
    print(f"\n{base['hardware']}; {args.task}, {args.size}, {args.worlds} worlds and batch "
          f"{args.batch_per_gpu}x{args.batch_length} per GPU, train ratio {args.train_ratio}, "
          f"cuda graph {base['cuda_graph']}")
    print(f"{'GPUs':>4} {'global batch':>12} {'updates/s':>10} {'replayed steps/s':>17} {'eff.':>5} "
          f"{'learn env steps/s':>18} {'learn updates/s':>16} {'eff.':>5}")
    for row in rows:
        n = row["gpus"] / base["gpus"]
        train_eff = row["replayed_steps_per_s"] / (n * base["replayed_steps_per_s"])
        learn_eff = row["learn_env_steps_per_s"] / (n * base["learn_env_steps_per_s"])
        print(f"{row['gpus']:>4} {row['global_batch']:>12} {row['train_updates_per_s']:>10.1f} "
              f"{row['replayed_steps_per_s']:>17.0f} {train_eff:>5.0%} {row['learn_env_steps_per_s']:>18.0f} "
              f"{row['learn_updates_per_s']:>16.1f} {learn_eff:>5.0%}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gpus", type=positive_int, nargs="+", default=[1, 2, 4], help="GPU (rank) counts to compare")
    parser.add_argument("--device", choices=["cuda", "cpu"], default="cuda", help="cpu: gloo ranks, a smoke test")
    parser.add_argument("--task", default="OrbitalNavigation-v0")
    parser.add_argument("--worlds", type=positive_int, default=512, help="worlds per GPU")
    parser.add_argument("--size", default="size1m")
    parser.add_argument("--batch-per-gpu", type=positive_int, default=16)
    parser.add_argument("--batch-length", type=positive_int, default=64)
    parser.add_argument("--train-ratio", type=positive_float, default=32.0)
    parser.add_argument("--updates", type=positive_int, default=100, help="timed model.train updates")
    parser.add_argument("--env-steps", type=positive_int, default=100,
                        help="timed learn iterations (steps of every world)")
    parser.add_argument("--no-cuda-graph", action="store_true")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--json", help="also write the rows to this JSON file")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.worker:
        worker(args)
    else:
        launch(args, argv)


if __name__ == "__main__":
    main()
