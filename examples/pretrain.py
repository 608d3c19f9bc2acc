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
import json
import os
import pathlib
import time
from typing import Any

import task_baselines
import torch.distributed as dist
from cli import non_negative_int, positive_int, task_option
from curves import LearningCurve, plot_curves
from gymnasium import spaces
from protocol import PROTOCOLS, Protocol, select_protocol
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv
from tasks import DEGRADATIONS, OBSERVATION_SCALES, REWARD_SCALES, TASK_OPTIONS, in_task_units, make_env

from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import CheckpointEvery, RunFolder
from sb3_dreamer.distributed import DataParallelDreamerV3, DistributedContext, init_distributed

EVAL_SEED = 12345
"""Seed of the evaluation worlds: every row of a curve, and every run, scores the same worlds."""


def policy_for(space: spaces.Space) -> str:
    """``MultiInputPolicy`` for Dict observations, ``MlpPolicy`` otherwise."""
    return "MultiInputPolicy" if isinstance(space, spaces.Dict) else "MlpPolicy"


def resume(run: RunFolder, env: VecEnv, context: DistributedContext, settings: dict[str, Any],
           tensorboard_log: str | None) -> DreamerV3 | None:
    """The model of ``run``'s newest complete checkpoint, or None when it has none; a run started
    with other settings is refused."""
    checkpoint = run.latest()
    if checkpoint is None:
        return None
    if checkpoint.metadata != settings:
        raise ValueError(f"run folder {run.folder} was started with {checkpoint.metadata}; this run asks for "
                         f"{settings}: resume it with those settings or pick another --run-dir")
    model = checkpoint.load(env, cls=DataParallelDreamerV3, device=context.device, tensorboard_log=tensorboard_log)
    if context.is_main:
        print(f"resumed from {checkpoint.folder} at {model.num_timesteps} steps")
    return model


def observation_scales(task: str) -> dict[str, list[list[float]]]:
    """``OBSERVATION_SCALES[task]`` as a run's settings hold it (JSON lists)."""
    return {key: [list(span) for span in spans] for key, spans in OBSERVATION_SCALES.get(task, {}).items()}


def pretrain(protocol: Protocol, task: str, steps: int, num_envs: int, seed: int, broken: bool = False,
             device: str = "auto", tensorboard_log: str | None = None, progress_bar: bool = False,
             run: RunFolder | None = None, checkpoint_every: int = 0, checkpoint_replay: bool = False,
             resume_run: bool = False, callbacks: list[BaseCallback] | None = None,
             init: pathlib.Path | None = None, options: dict[str, Any] | None = None) -> DreamerV3:
    """A DreamerV3 trained for ``steps`` env steps on ``task`` (the broken robot when ``broken``:
    the paper's agent retrained from scratch); data-parallel over ``num_envs`` worlds under torchrun.

    With ``checkpoint_every`` it checkpoints into ``run`` (rank 0 writes); with ``resume_run`` it
    continues from ``run``'s newest complete checkpoint, if there is one, up to ``steps``.
    ``callbacks`` (e.g. a :class:`~curves.LearningCurve`) run after the checkpoint callback. With
    ``init`` (a saved model, e.g. a shipped agent) a fresh run starts from that model and its
    counters instead of a new one, and trains on up to ``steps``. A new run's first
    ``protocol.demonstrations[task]`` steps are the task's scripted controller acting
    (``DreamerV3.learn_from_demonstrations``); a run resumed from a checkpoint without its replay
    starts with as many again, so its replay holds them as the original's did. ``options``
    override the task's ``TASK_OPTIONS`` and are part of the run's settings.
    """
    context = init_distributed(device)
    if num_envs % context.world_size:
        raise ValueError(f"{num_envs} worlds do not split evenly over {context.world_size} ranks")
    if (checkpoint_every or resume_run) and run is None:
        raise ValueError("checkpoints and resuming need a run folder (run=RunFolder(...))")
    options = options or {}
    env = make_env(task, broken=broken, num_envs=num_envs // context.world_size, seed=seed + context.rank,
                   device=context.device, **options)
    demo_steps = 0 if init is not None else protocol.demonstrations.get(task, 0)
    task_options = {**TASK_OPTIONS.get(task, {}), **options}
    settings = {"task": task, "envs": num_envs, "seed": seed, "broken": broken,
                "options": json.loads(json.dumps(task_options)),  # as the run folder's JSON holds them
                "demonstrations": demo_steps, "model": protocol.model_for(task),
                "reward_scale": REWARD_SCALES.get(task, 1.0), "observation_scales": observation_scales(task)}
    model = resume(run, env, context, settings, tensorboard_log) if resume_run else None
    resumed = model is not None
    if not resumed:
        if run is not None and run.latest() is not None:
            raise FileExistsError(f"run folder {run.folder} already holds checkpoints: pass --resume to continue "
                                  "that run, or choose another --run-dir")
        if init is not None:
            model = DataParallelDreamerV3.load(init, env=env, device=context.device, tensorboard_log=tensorboard_log)
        else:
            model = DataParallelDreamerV3(policy_for(env.observation_space), env, seed=seed, device=context.device,
                                          tensorboard_log=tensorboard_log, **protocol.model_for(task))
    callback = list(callbacks or [])
    if checkpoint_every:
        callback.insert(0, CheckpointEvery(run, checkpoint_every, replay=checkpoint_replay, metadata=settings))
    fresh = not resumed and init is None
    if resumed and len(model.replay_buffer) == 0:  # a checkpoint without its replay: show them again
        shown = min(demo_steps, max(steps - model.num_timesteps, 0))
    else:
        shown = max(min(demo_steps, steps) - model.num_timesteps, 0)
    if shown:
        demo = in_task_units(task_baselines.demonstrator(task, task_options), env)
        model.learn_from_demonstrations(demo, shown,
                                        action_noise=protocol.demonstration_noise.get(task, 0.0), callback=callback,
                                        tb_log_name=task, reset_num_timesteps=fresh, progress_bar=progress_bar)
        fresh = False
    # One TensorBoard name per task: a continued learn logs to its name's newest run, never another task's.
    model.learn(max(steps - model.num_timesteps, 0), callback=callback, tb_log_name=task, reset_num_timesteps=fresh,
                progress_bar=progress_bar)
    return model


def _is_main_rank() -> bool:
    """Rank 0 under torchrun (``RANK`` unset: a plain run)."""
    return int(os.environ.get("RANK", "0")) == 0


def learning_curve(task: str, args: argparse.Namespace) -> LearningCurve:
    """The evaluation callback of ``--eval-every``: fresh seeded nominal worlds, rows in ``<run-dir>/curve.csv``."""
    eval_env = make_env(task, broken=False, num_envs=args.eval_worlds, seed=EVAL_SEED, **dict(args.option))
    return LearningCurve(eval_env, args.run_dir / "curve.csv", args.eval_every, seed=EVAL_SEED,
                         resume=args.resume or args.init is not None, verbose=1)


def reference_levels(task: str, worlds: int, options: dict[str, Any] | None = None) -> dict[str, float]:
    """Zero-action, random-action and scripted-controller progress on the evaluation worlds of a
    Newton task, labelled for the plot; none for the toy, which has no scripted controller."""
    if task not in task_baselines.TASKS:
        return {}
    scores = task_baselines.reference_scores(task, worlds, EVAL_SEED, names=("zero", "random", "scripted"),
                                             options=options)
    labels = {"zero": "zero action", "random": "random action", "scripted": "scripted controller"}
    return {f"{labels[name]} ({value:.2f})": value for name, value in scores.items()}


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
    curve = learning_curve(task, args) if args.eval_every and _is_main_rank() else None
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
