"""Pre-train DreamerV3 on the nominal robot (domain-randomised worlds for the Newton tasks).

    python examples/pretrain.py --preset quick                      # PointReach, CPU, ~5 minutes
    python examples/pretrain.py --preset paper --task OrbitalNavigation-v0 --device cuda
    torchrun --nproc_per_node=4 examples/pretrain.py --preset paper --task OrbitalNavigation-v0

Under torchrun each GPU steps ``--envs / N`` worlds and the update is data-parallel
(``sb3_dreamer.distributed``); ``--steps``, ``--envs`` and the batch keep their single-GPU meaning.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import torch.distributed as dist
from gymnasium import spaces
from protocol import PROTOCOLS, Protocol, select_protocol
from tasks import DEGRADATIONS, make_env

from sb3_dreamer import DreamerV3
from sb3_dreamer.distributed import DataParallelDreamerV3, init_distributed


def policy_for(space: spaces.Space) -> str:
    """``MultiInputPolicy`` for Dict observations, ``MlpPolicy`` otherwise."""
    return "MultiInputPolicy" if isinstance(space, spaces.Dict) else "MlpPolicy"


def pretrain(protocol: Protocol, task: str, steps: int, num_envs: int, seed: int, broken: bool = False,
             device: str = "auto", tensorboard_log: str | None = None, progress_bar: bool = False) -> DreamerV3:
    """A DreamerV3 trained for ``steps`` env steps on ``task`` (the broken robot when ``broken``:
    the paper's agent retrained from scratch); data-parallel over ``num_envs`` worlds under torchrun."""
    context = init_distributed(device)
    if num_envs % context.world_size:
        raise ValueError(f"{num_envs} worlds do not split evenly over {context.world_size} ranks")
    env = make_env(task, broken=broken, num_envs=num_envs // context.world_size, seed=seed + context.rank,
                   device=context.device)
    model = DataParallelDreamerV3(policy_for(env.observation_space), env, seed=seed, device=context.device,
                                  tensorboard_log=tensorboard_log, **protocol.model)
    model.learn(steps, progress_bar=progress_bar)
    return model


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), help="default: the preset's first task")
    parser.add_argument("--steps", type=int, help="env steps over all worlds (default: the preset's)")
    parser.add_argument("--envs", type=int, help="parallel worlds (default: the preset's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("pretrained"), help="checkpoint path (.zip)")
    parser.add_argument("--tensorboard-log", help="TensorBoard log directory")
    parser.add_argument("--progress-bar", action="store_true")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    task = args.task or protocol.tasks[0]
    steps = args.steps or protocol.pretrain_steps
    start = time.perf_counter()
    model = pretrain(protocol, task, steps, args.envs or protocol.pretrain_envs, args.seed,
                     device=args.device, tensorboard_log=args.tensorboard_log, progress_bar=args.progress_bar)
    model.save(args.out)  # rank 0 writes; the other ranks' save is a no-op
    if model.rank == 0:
        print(f"pre-trained on {task} for {steps} steps in {time.perf_counter() - start:.0f} s -> {args.out}")
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
