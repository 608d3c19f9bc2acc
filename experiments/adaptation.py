"""Adaptation as the protocols run it: the shipped agents, the worlds an agent adapts and is scored
on, and one adaptation run of either mode (``examples/adapt.py`` is its command line)."""

from __future__ import annotations

import pathlib

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from experiments.protocol import Protocol
from experiments.tasks import make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import ProgressCallback

#: The shipped pre-trained agents, ``<task>.zip`` (see its README).
CHECKPOINTS = pathlib.Path(__file__).resolve().parents[1] / "examples" / "checkpoints"
MODES = ("reward-free", "privileged")


def adaptation_env(task: str, seed: int, device: str = "auto", broken: bool = True) -> VecEnv:
    """The world an agent adapts on, as in the paper: one broken robot with nominal physics
    (``broken=False``: the nominal robot, a control)."""
    return make_env(task, broken=broken, num_envs=1, seed=seed, randomize=False,
                    device=None if device == "auto" else device)


def load_for_adaptation(checkpoint: pathlib.Path, task: str, seed: int, device: str = "auto",
                        broken: bool = True, **overrides) -> tuple[DreamerV3, VecEnv]:
    """The pre-trained agent (with ``DreamerV3.load`` ``overrides``) and its :func:`adaptation_env`,
    both seeded with ``seed``."""
    env = adaptation_env(task, seed, device, broken)
    model = DreamerV3.load(checkpoint, env=env, device=device, **overrides)
    model.set_random_seed(seed)
    return model, env


def evaluation_env(task: str, broken: bool, seed: int, device: str = "auto", worlds: int = 1) -> VecEnv:
    """The fresh evaluation worlds of ``seed`` (nominal physics): the same episodes for every agent."""
    return make_env(task, broken=broken, num_envs=worlds, seed=seed + 1000, randomize=False,
                    device=None if device == "auto" else device)


def adapt(model: DreamerV3, env, protocol: Protocol, mode: str, minutes: float | None = None,
          progress_bar: bool = False, freeze: str | None = None, policy_anchor: float = 0.0,
          callbacks: list[BaseCallback] | None = None) -> ProgressCallback:
    """Run ``mode`` adaptation for ``minutes`` of interaction; returns the progress it recorded.

    ``freeze`` defaults to the protocol's for reward-free adaptation and ``"all"`` for privileged;
    ``policy_anchor`` is ``reward_free_adapt``'s (0: none, as the paper). ``callbacks`` run after
    the progress recorder (e.g. a :class:`~sb3_dreamer.evaluation.PeriodicEvaluation`).
    """
    if mode not in MODES:
        raise ValueError(f"unknown adaptation mode {mode!r}; choose one of {MODES}")
    method = model.reward_free_adapt if mode == "reward-free" else model.adapt
    freeze = freeze or (protocol.freeze if mode == "reward-free" else "all")
    progress = ProgressCallback()
    method(env, minutes=minutes or protocol.minutes, train_ratio=protocol.train_ratio, freeze=freeze,
           world_model_lr=protocol.world_model_lr, actor_critic_lr=protocol.actor_critic_lr,
           action_noise=protocol.action_noise, policy_anchor=policy_anchor, callback=[progress, *(callbacks or [])],
           progress_bar=progress_bar)
    return progress
