"""Throughput of the adaptation loop, and what 60 minutes of interaction cost in wall-clock time.

    python examples/benchmark_adaptation.py --device cuda                       # OrbitalNavigation, size1m
    python examples/benchmark_adaptation.py --task PointReach --preset quick --device cpu

Times ``reward_free_adapt`` and ``adapt`` on one broken world at the preset's training ratio
(2048 for ``paper``) from an untrained agent (an update costs the same whatever the weights),
after a short warm-up run that compiles Warp kernels. Env steps/s is updates/s over the updates
per env step; each timed run also includes one CUDA-graph capture and the first sequence of
steps before any update, so use enough ``--steps``.
"""

from __future__ import annotations

import argparse
import time

import torch
from pretrain import policy_for
from stable_baselines3.common.callbacks import BaseCallback
from protocol import PROTOCOLS, select_protocol
from tasks import DEGRADATIONS, make_env

from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import control_dt


class CountUpdates(BaseCallback):
    """The updates of one adaptation run (the model's own ``_n_updates`` is restored afterwards)."""

    def _on_training_start(self) -> None:
        self.updates = -self.model._n_updates

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.updates += self.model._n_updates


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="paper")
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), default="OrbitalNavigation-v0")
    parser.add_argument("--steps", type=int, default=1000, help="timed env steps per method")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    env = make_env(args.task, broken=True, num_envs=1, seed=0, randomize=False,
                   device=None if args.device == "auto" else args.device)
    model = DreamerV3(policy_for(env.observation_space), env, seed=0, device=args.device, **protocol.model)
    model.learning_starts = 0  # update as soon as the fresh replay holds one sequence
    per_step = protocol.train_ratio / (model.batch_size * model.batch_length)
    kwargs = {"train_ratio": protocol.train_ratio, "world_model_lr": protocol.world_model_lr}
    rows = []
    for name in ("reward_free_adapt", "adapt"):
        method = getattr(model, name)
        method(env, steps=model.batch_length + 16, **kwargs)  # compile kernels, allocate
        counter = CountUpdates()
        start = time.perf_counter()
        method(env, steps=args.steps, callback=counter, **kwargs)
        if model.device.type == "cuda":
            torch.cuda.synchronize()
        ups = counter.updates / (time.perf_counter() - start)
        steps_per_s = ups / per_step
        per_hour = 3600.0 / control_dt(env)
        rows.append((name, ups, steps_per_s, per_hour / steps_per_s / 60.0))
    print(f"{args.task} ({DEGRADATIONS[args.task]}), {protocol.model['size']}, ratio {protocol.train_ratio:g}, "
          f"device {model.device}")
    print(f"{'method':<20}{'updates/s':>11}{'env steps/s':>13}{'wall min per 60 min':>21}")
    for name, ups, steps_per_s, minutes in rows:
        print(f"{name:<20}{ups:>11.1f}{steps_per_s:>13.2f}{minutes:>21.1f}")


if __name__ == "__main__":
    main()
