"""Throughput of the DreamerV3 update, or (with --env) of a Newton task.

Agent: updates/s and replayed steps/s for a model size on a device, plus the split of one eager
update between the world model and behaviour (imagination, actor, critic)::

    python -m experiments.benchmark --size size1m --device cuda
    python -m experiments.benchmark --size debug --batch-size 8 --batch-length 32 --device cpu
    python -m experiments.benchmark --size debug --batch-size 8 --batch-length 32 --device cpu --image 64

Env: ``--env`` hands the remaining arguments to ``experiments/env_benchmark.py``::

    python -m experiments.benchmark --env OrbitalNavigation-v0 --device cpu --worlds 1 64 512
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from experiments.cli import non_negative_int, positive_int
from sb3_dreamer import DreamerV3
from sb3_dreamer.observations import ObservationSpec
from sb3_dreamer.update import LossScales, dreamer_loss
from sb3_dreamer.world_model import Latent


class _ShapeEnv(gym.Env):
    """An env that only carries spaces: the benchmark fills the replay directly. With ``image``
    pixels a side, it observes a channel-first RGB image instead of ``obs_dim`` numbers."""

    def __init__(self, obs_dim: int, action_dim: int, image: int = 0) -> None:
        if image:
            self.observation_space = spaces.Box(0, 255, (3, image, image), np.uint8)
        else:
            self.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def _random_observation(n: int, spec: ObservationSpec, gen: torch.Generator) -> torch.Tensor:
    if spec.image:
        return torch.randint(0, 256, (n, *spec.shape), generator=gen, dtype=torch.uint8)
    return torch.randn(n, *spec.shape, generator=gen)


def _fill_replay(model: DreamerV3, steps: int) -> None:
    replay, policy = model.replay_buffer, model.policy
    gen = torch.Generator(device="cpu").manual_seed(0)
    for t in range(steps):
        record = {k: _random_observation(replay.n_envs, spec, gen) for k, spec in policy.obs_specs.items()}
        record.update(
            action=torch.rand(replay.n_envs, policy.action_dim, generator=gen) * 2 - 1,
            reward=torch.randn(replay.n_envs, generator=gen),
            is_first=torch.full((replay.n_envs,), t % 500 == 0),
            is_last=torch.zeros(replay.n_envs, dtype=torch.bool),
            is_terminal=torch.zeros(replay.n_envs, dtype=torch.bool),
            # Zero latents: what the update costs does not depend on their values.
            deter=torch.zeros(replay.n_envs, replay.data["deter"].shape[-1]),
            stoch=torch.zeros(replay.n_envs, replay.data["stoch"].shape[-1]),
        )
        replay.add(record)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_split(model: DreamerV3, repeats: int) -> tuple[float, float]:
    """Seconds per eager world-model step and per eager behaviour step (forward + backward).

    The world-model part is its loss alone; the behaviour part (imagination, actor, critic and
    the replay value loss) is the full loss minus that.
    """
    policy = model.policy
    batch, _ = model.replay_buffer.sample(model.batch_size, model.batch_length + 1)
    amp = model._updater.amp
    device = model.device
    size = policy.model_size
    start = Latent(batch["deter"][:, 0], batch["stoch"][:, 0].reshape(model.batch_size, size.stoch, size.classes))
    seq = {k: v[:, 1:] for k, v in batch.items() if k not in ("deter", "stoch", "action")}

    def world_model_loss() -> torch.Tensor:
        return policy.world_model.loss(seq, start, batch["action"][:, :-1], LossScales().world_model()).loss

    def full_loss() -> torch.Tensor:
        return dreamer_loss(policy, batch, LossScales())[0]

    def run(loss_fn) -> float:
        _sync(device)
        begin = time.perf_counter()
        for _ in range(repeats):
            policy.optimizer.zero_grad(set_to_none=True)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                loss = loss_fn()
            loss.backward()
        _sync(device)
        return (time.perf_counter() - begin) / repeats

    run(full_loss)
    world = run(world_model_loss)
    total = run(full_loss)
    return world, max(total - world, 0.0)


def agent_benchmark(args: argparse.Namespace) -> None:
    torch.manual_seed(0)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    model = DreamerV3(
        "CnnPolicy" if args.image else "MlpPolicy",
        _ShapeEnv(args.obs_dim, args.action_dim, args.image),
        size=args.size,
        batch_size=args.batch_size,
        batch_length=args.batch_length,
        buffer_size=max(10_000, 4 * args.batch_length),
        config={"imag_last": args.imag_last} if args.imag_last else None,
        cuda_graph=False if args.no_cuda_graph else None,
        amp=False if args.no_amp else None,
        compile=args.compile,
        device=device,
        seed=0,
    )
    _fill_replay(model, max(1_000, 4 * args.batch_length))
    model.train(args.warmup)
    _sync(device)
    start = time.perf_counter()
    model.train(args.updates)
    _sync(device)
    seconds = (time.perf_counter() - start) / args.updates
    world, behaviour = _time_split(model, max(3, args.updates // 10))
    params = sum(p.numel() for p in model.policy.parameters())
    cpu = f"{platform.processor() or 'cpu'} ({torch.get_num_threads()} threads)"
    hardware = torch.cuda.get_device_name(device) if device.type == "cuda" else cpu
    mode = "cuda-graph" if model._updater.cuda_graph else "eager"
    mode += "+bf16" if model._updater.amp else "+fp32"
    mode += "+compile" if model._updater.compile else ""
    print(f"hardware: {hardware}; torch {torch.__version__}")
    observed = f"{args.image}x{args.image}x3" if args.image else f"{args.obs_dim}-D"
    print(f"{'size':>8} {'obs':>9} {'params':>9} {'batch':>7} {'mode':>24} {'ms/update':>10} {'updates/s':>10} "
          f"{'replayed steps/s':>17} {'world model ms':>15} {'behaviour ms':>13}")
    print(f"{args.size:>8} {observed:>9} {params / 1e6:>8.2f}M {args.batch_size:>3}x{args.batch_length:<3} {mode:>24} "
          f"{seconds * 1e3:>10.2f} {1 / seconds:>10.1f} {args.batch_size * args.batch_length / seconds:>17.0f} "
          f"{world * 1e3:>15.2f} {behaviour * 1e3:>13.2f}")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="size1m")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch-size", type=positive_int, default=16)
    parser.add_argument("--batch-length", type=positive_int, default=64)
    parser.add_argument("--imag-last", type=non_negative_int, default=0, help="imagine from the last K states (0: all)")
    parser.add_argument("--obs-dim", type=positive_int, default=24)
    parser.add_argument("--image", type=non_negative_int, default=0,
                        help="observe an RGB image this many pixels a side (CnnPolicy) instead of --obs-dim numbers")
    parser.add_argument("--action-dim", type=positive_int, default=6)
    parser.add_argument("--updates", type=positive_int, default=50)
    parser.add_argument("--warmup", type=non_negative_int, default=5,
                        help="updates before timing (graph capture included)")
    parser.add_argument("--no-cuda-graph", action="store_true")
    parser.add_argument("--no-amp", action="store_true")
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                        help="torch.compile the update's loops (default: on CUDA only)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads on CPU")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if "--env" in argv:
        from experiments.env_benchmark import main as env_main

        env_main(argv)
        return
    agent_benchmark(parse_args(argv))


if __name__ == "__main__":
    main()
