"""Env steps per second of a newton_tasks env, for several world counts, on one device.

Two paths are timed with random actions, counting observations, rewards and automatic resets:
``step_torch`` (tensors stay on the sim device: the simulation alone) and ``step`` (SB3's numpy
boundary, with per-world infos). Prints one table row per world count.

    python -m experiments.env_benchmark --env OrbitalNavigation-v0 --device cpu --worlds 1 64 512
    python -m experiments.env_benchmark --env OrbitalNavigation-v0 --device cuda --worlds 1 512 4096 16384 65536
    python -m experiments.env_benchmark --env Screwdriving-v0 --device cpu --worlds 1 16 --camera 64 64
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable, Sequence

import torch
import warp as wp

from experiments.cli import non_negative_int, positive_float, positive_int
from newton_tasks import make_vec_env


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="OrbitalNavigation-v0", help="registered task id")
    parser.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (default: cuda when available)")
    parser.add_argument("--worlds", type=positive_int, nargs="+", default=[1, 64, 512, 4096],
                        help="world counts to time")
    parser.add_argument("--seconds", type=positive_float, default=3.0, help="time budget per path and world count")
    parser.add_argument("--numpy-max-worlds", type=non_negative_int, default=4096,
                        help="skip the numpy path above this many worlds (its per-world infos dominate)")
    parser.add_argument("--no-graph", action="store_true", help="run the kernels eagerly (no graph capture)")
    parser.add_argument("--camera", type=positive_int, nargs=2, default=None, metavar=("WIDTH", "HEIGHT"),
                        help="add the camera observation (newton_tasks.camera) at this resolution")
    return parser.parse_args(argv)


HEADER = f"{'worlds':>8} {'build s':>8} {'step_torch env-steps/s':>24} {'step (numpy) env-steps/s':>26}"


def steps_per_second(step: Callable[[int], None], seconds: float, sync: Callable[[], None]) -> float:
    """Calls ``step(i)`` until ``seconds`` have passed (after 5 warm-up calls); returns calls per second."""
    for i in range(5):
        step(i)
    sync()
    n, start = 0, time.perf_counter()
    while True:
        step(n)
        n += 1
        if n % 10 == 0:
            sync()
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                return n / elapsed


def device_name(device: wp.context.Device) -> str:
    if device.is_cuda:
        return f"{device.name} ({device.alias})"
    return f"CPU ({platform.machine()}, {os.cpu_count()} cores; Warp's CPU kernels use one)"


def time_world_count(args: argparse.Namespace, worlds: int, print_header: bool) -> dict[str, float]:
    """Build an env of ``worlds`` worlds and time both paths."""
    start = time.perf_counter()
    env = make_vec_env(args.env, num_envs=worlds, device=args.device, seed=0, capture_graph=not args.no_graph,
                       camera=args.camera)
    build = time.perf_counter() - start
    if print_header:
        camera = f", camera {args.camera[0]}x{args.camera[1]}" if args.camera else ""
        print(f"{args.env} on {device_name(env.sim_device)}, graph capture {'off' if args.no_graph else 'on'}{camera}")
        print(HEADER)
    sync = (lambda: torch.cuda.synchronize(env.device)) if env.device.type == "cuda" else (lambda: None)
    generator = torch.Generator(device=env.device).manual_seed(0)
    actions = torch.rand((8, worlds, *env.action_space.shape), generator=generator, device=env.device) * 2 - 1
    env.reset_torch()
    torch_rate = steps_per_second(lambda i: env.step_torch(actions[i % 8]), args.seconds, sync) * worlds
    numpy_rate = float("nan")
    if worlds <= args.numpy_max_worlds:
        actions_np = actions.cpu().numpy()
        env.reset()
        numpy_rate = steps_per_second(lambda i: env.step(actions_np[i % 8]), args.seconds, sync) * worlds
    env.close()
    print(f"{worlds:>8} {build:>8.1f} {torch_rate:>24,.0f} {numpy_rate:>26,.0f}", flush=True)
    return {"worlds": worlds, "build_s": build, "step_torch": torch_rate, "step_numpy": numpy_rate}


def main(argv: Sequence[str] | None = None) -> list[dict[str, float]]:
    """Run the benchmark and print the table; returns one dict per world count."""
    args = parse_args(argv)
    torch.set_num_threads(1)
    return [time_world_count(args, worlds, print_header=(i == 0)) for i, worlds in enumerate(args.worlds)]


if __name__ == "__main__":
    main()
