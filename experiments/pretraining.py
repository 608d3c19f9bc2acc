"""Pre-training as the protocols run it: the model and settings of a run, resuming it from its run
folder, the scripted demonstrations it starts with, and its learning curve's reference levels
(``examples/pretrain.py`` is its command line)."""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any

from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from experiments import task_baselines
from experiments.curves import LearningCurve
from experiments.protocol import Protocol
from experiments.tasks import OBSERVATION_SCALES, REWARD_SCALES, TASK_OPTIONS, in_task_units, make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import CheckpointEvery, RunFolder
from sb3_dreamer.distributed import DataParallelDreamerV3, DistributedContext, init_distributed

EVAL_SEED = 12345
"""Seed of the evaluation worlds: every row of a curve, and every run, scores the same worlds."""
RESUME_REFILL_STEPS = 96_000
"""Env steps of its own actor a run resumed without its replay collects before its next update."""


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
             init: pathlib.Path | None = None, options: dict[str, Any] | None = None,
             refill_steps: int = RESUME_REFILL_STEPS) -> DreamerV3:
    """A DreamerV3 trained for ``steps`` env steps on ``task`` (the broken robot when ``broken``:
    the paper's agent retrained from scratch); data-parallel over ``num_envs`` worlds under torchrun.

    With ``checkpoint_every`` it checkpoints into ``run`` (rank 0 writes); with ``resume_run`` it
    continues from ``run``'s newest complete checkpoint, if there is one, up to ``steps``.
    ``callbacks`` (e.g. a :class:`~experiments.curves.LearningCurve`) run after the checkpoint callback. With
    ``init`` (a saved model, e.g. a shipped agent) a fresh run starts from that model and its
    counters instead of a new one, and trains on up to ``steps``. A new run's first
    ``protocol.demonstrations[task]`` steps are the task's scripted controller acting
    (``DreamerV3.learn_from_demonstrations``). A run resumed from a checkpoint without its replay
    refills it before its next update (``DreamerV3.fill_replay``): as many demonstrations again,
    then ``refill_steps`` of its own actor's steps, within ``steps``. (Training on at once on the
    demonstrations alone took an orbital run from progress 0.71 to 0.07 in 24 K steps.) So does a
    run started from ``init``, with its own actor's steps only. ``options``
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
    noise = protocol.demonstration_noise.get(task, 0.0)
    demo = in_task_units(task_baselines.demonstrator(task, task_options), env) if demo_steps else None
    if (resumed or init is not None) and len(model.replay_buffer) == 0:
        refill = {"callback": callback, "tb_log_name": task, "reset_num_timesteps": False,
                  "progress_bar": progress_bar}
        if demo is not None:
            model.fill_replay(min(demo_steps, max(steps - model.num_timesteps, 0)), demonstrator=demo,
                              action_noise=noise, **refill)
        model.fill_replay(min(refill_steps, max(steps - model.num_timesteps, 0)), **refill)
    shown = 0 if resumed else max(min(demo_steps, steps) - model.num_timesteps, 0)
    if shown:
        model.learn_from_demonstrations(demo, shown, action_noise=noise, callback=callback,
                                        tb_log_name=task, reset_num_timesteps=fresh, progress_bar=progress_bar)
        fresh = False
    # One TensorBoard name per task: a continued learn logs to its name's newest run, never another task's.
    model.learn(max(steps - model.num_timesteps, 0), callback=callback, tb_log_name=task, reset_num_timesteps=fresh,
                progress_bar=progress_bar)
    return model


def is_main_rank() -> bool:
    """Rank 0 under torchrun (``RANK`` unset: a plain run)."""
    return int(os.environ.get("RANK", "0")) == 0


def learning_curve(task: str, run_dir: pathlib.Path, every: int, worlds: int, resume: bool,
                   options: dict[str, Any] | None = None) -> LearningCurve:
    """The evaluation callback of a run: every ``every`` steps, one episode on each of ``worlds``
    fresh seeded nominal worlds (``options`` over the task's), rows in ``<run_dir>/curve.csv``
    (appended to when ``resume``)."""
    eval_env = make_env(task, broken=False, num_envs=worlds, seed=EVAL_SEED, **(options or {}))
    return LearningCurve(eval_env, run_dir / "curve.csv", every, seed=EVAL_SEED, resume=resume, verbose=1)


def reference_levels(task: str, worlds: int, options: dict[str, Any] | None = None) -> dict[str, float]:
    """Zero-action, random-action and scripted-controller progress on the evaluation worlds of a
    Newton task, labelled for the plot; none for the toy, which has no scripted controller."""
    if task not in task_baselines.TASKS:
        return {}
    scores = task_baselines.reference_scores(task, worlds, EVAL_SEED, names=("zero", "random", "scripted"),
                                             options=options)
    labels = {"zero": "zero action", "random": "random action", "scripted": "scripted controller"}
    return {f"{labels[name]} ({value:.2f})": value for name, value in scores.items()}
