"""Speed of reward-free adaptation against real time, per task and protocol.

    python -m experiments.benchmark_adaptation --device cpu                     # the three tasks, paper and cpu
    python -m experiments.benchmark_adaptation --task OrbitalNavigation-v0 --preset paper --updates 200
    python -m experiments.benchmark_adaptation --device cuda --updates 500

For each task and protocol, runs ``reward_free_adapt`` (``--method adapt`` for the privileged
baseline) on one broken world at the protocol's training ratio (2048 for ``paper``, 128 for
``cpu``) and reports updates/s, env steps/s and the real-time ratio: seconds of interaction (env
steps times the task's ``control_dt``) per wall-clock second. A ratio of 1 keeps up with the
robot; the updates/s that needs is printed beside it. Env steps/s are the steady state, updates/s
over the updates per env step; the timed run's wall time also holds the env steps that fill the
fresh replay before the first update, so the figures are slight lower bounds. The agent is
untrained (an update costs the same whatever the weights); a short warm-up run first compiles
Warp kernels (and, with ``compile``, the update's loops).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import torch

from experiments.cli import positive_int
from experiments.pretraining import policy_for
from experiments.protocol import PROTOCOLS, select_protocol
from experiments.tasks import DEGRADATIONS, make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import UpdateCounter, control_dt

NEWTON_TASKS = ("OrbitalNavigation-v0", "PlanetaryTraversal-v0", "Screwdriving-v0")
#: Replay capacity of the timed agents: 60 minutes of one world at 50 Hz.
REPLAY_STEPS = 200_000


def measure(task: str, preset: str, method: str, updates: int, device: str, compile: bool | None) -> dict:
    """One timed adaptation run of about ``updates`` updates; its speed and real-time ratio."""
    protocol = PROTOCOLS[preset]
    env = make_env(task, broken=True, num_envs=1, seed=0, randomize=False, device=None if device == "auto" else device)
    dt = control_dt(env)
    if dt is None:
        raise ValueError(f"{task} reports no control_dt, so its real-time ratio is unknown")
    # The paper's 5 M-step replay would take 13 GiB; an update costs the same at any replay size.
    kwargs = {**protocol.model, "buffer_size": min(protocol.model.get("buffer_size", REPLAY_STEPS), REPLAY_STEPS)}
    if compile is not None:
        kwargs["compile"] = compile
    model = DreamerV3(policy_for(env.observation_space), env, seed=0, device=device, **kwargs)
    per_step = protocol.train_ratio / (model.batch_size * model.batch_length)  # updates per env step
    run = getattr(model, method)
    options = {"train_ratio": protocol.train_ratio, "world_model_lr": protocol.world_model_lr}
    run(env, steps=model.batch_length + math.ceil(2 / per_step), **options)  # compile kernels, allocate
    counter = UpdateCounter()
    steps = model.batch_length + math.ceil(updates / per_step)
    start = time.perf_counter()
    run(env, steps=steps, callback=counter, **options)
    if model.device.type == "cuda":
        torch.cuda.synchronize()
    ups = counter.updates / (time.perf_counter() - start)
    env.close()
    return dict(task=task, hz=1.0 / dt, preset=preset, batch=model.batch_size,
                length=model.batch_length, ratio=protocol.train_ratio, compile=model._updater.compile,
                updates=counter.updates, updates_per_s=ups, steps_per_s=ups / per_step, real_time=ups / per_step * dt,
                needed=per_step / dt, device=str(model.device))


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", nargs="+", choices=sorted(DEGRADATIONS), default=list(NEWTON_TASKS))
    parser.add_argument("--preset", nargs="+", choices=sorted(PROTOCOLS), default=["paper", "cpu"])
    parser.add_argument("--method", choices=("reward_free_adapt", "adapt"), default="reward_free_adapt")
    parser.add_argument("--updates", type=positive_int, default=100, help="timed updates per run (about)")
    parser.add_argument("--device", default="auto", help="torch device of the agent: auto, cpu, cuda")
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                        help="torch.compile the update's loops (default: the protocol's setting)")
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="torch intra-op threads (default: 1 for the cpu and quick protocols, else torch's)")
    args = parser.parse_args(argv)
    rows = []
    print(f"{'task':<22}{'Hz':>4} {'preset':<7}{'batch':>6} {'ratio':>6} {'compile':>8}{'updates':>8}"
          f"{'updates/s':>10}{'env steps/s':>12}{'real time x':>12}{'updates/s for 1x':>17}", flush=True)
    for task in args.task:
        for preset in args.preset:
            select_protocol(preset)
            if args.threads:
                torch.set_num_threads(args.threads)
            r = measure(task, preset, args.method, args.updates, args.device, args.compile)
            rows.append(r)
            print(f"{task:<22}{r['hz']:>4.0f} {preset:<7}{r['batch']:>3}x{r['length']:<2} {r['ratio']:>6.0f} "
                  f"{r['compile']!s:>8}{r['updates']:>8}{r['updates_per_s']:>10.2f}{r['steps_per_s']:>12.3f}"
                  f"{r['real_time']:>12.4f}{r['needed']:>17.0f}", flush=True)
    print(f"method {args.method}, device {rows[0]['device']}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    return rows


if __name__ == "__main__":
    main()
