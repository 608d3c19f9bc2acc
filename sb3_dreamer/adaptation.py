"""Reward-free continual adaptation: which world-model parts train, and an env that hides rewards.

The paper's method (``FreezePolicy.preset("dynamics")``): after a morphological failure only the
sequence model and the dynamics prior keep training, on the KL between posterior and prior of new
reward-free transitions; encoder/posterior, decoder, reward and continue heads stay frozen, and the
actor-critic retrains in imagination on the frozen reward head.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_dreamer.validation import check_int, check_real
from sb3_dreamer.world_model import WorldModel

#: Names of the world-model losses a FreezePolicy may scale.
WORLD_MODEL_LOSSES = ("dyn", "rep", "rec", "rew", "con")
#: The KL of pre-training: the dynamics term (prior toward posterior) at 1.0, the
#: representation term at 0.1; both are KL(q || p), with different stop-gradients.
KL_LOSSES = {"dyn": 1.0, "rep": 0.1}


@dataclass(frozen=True)
class FreezePolicy:
    """Which world-model parts train during adaptation, and with which loss scales.

    :param trainable: names from ``WorldModel.PARTS``; every other world-model part is frozen.
    :param losses: scales of the world-model losses (``dyn``, ``rep``, ``rec``, ``rew``, ``con``);
        a loss absent or zero is not computed.
    The actor and critic always train, in imagination.
    """

    trainable: tuple[str, ...]
    losses: Mapping[str, float] = field(default_factory=lambda: dict(KL_LOSSES))

    def __post_init__(self) -> None:
        if isinstance(self.trainable, str) or not all(isinstance(p, str) for p in self.trainable):
            raise TypeError(f"trainable={self.trainable!r} must be a sequence of part names, e.g. "
                            "('rssm.sequence_model',)")
        if not isinstance(self.losses, Mapping):
            raise TypeError(f"losses={self.losses!r} must be a mapping of loss name to scale")
        object.__setattr__(self, "trainable", tuple(self.trainable))
        object.__setattr__(self, "losses", {k: check_real(f"losses[{k!r}]", v, 0.0) for k, v in self.losses.items()})
        unknown = sorted(set(self.trainable) - set(WorldModel.PARTS))
        if unknown:
            raise ValueError(f"unknown world-model parts {unknown}; known: {list(WorldModel.PARTS)}")
        bad = sorted(set(self.losses) - set(WORLD_MODEL_LOSSES))
        if bad:
            raise ValueError(f"unknown world-model losses {bad}; known: {list(WORLD_MODEL_LOSSES)}")

    @classmethod
    def preset(cls, name: str) -> FreezePolicy:
        """``"dynamics"`` (the paper), ``"anchored"``, ``"dynamics+continue"``, ``"all"`` or ``"none"``.

        ``"anchored"`` (ours) trains the paper's parts on the KL plus the reconstruction loss
        through the frozen decoder. It needs no reward; it keeps the sequence model's state
        readable by the frozen heads, which the KL alone lets drift (`docs/adaptation.md`).
        ``"none"`` keeps the whole world model as pre-trained, so only the actor-critic retrains:
        the control that shows what updating the world model adds.
        """
        dynamics = ("rssm.sequence_model", "rssm.dynamics_predictor")
        presets = {
            "dynamics": cls(dynamics, KL_LOSSES),
            "anchored": cls(dynamics, {**KL_LOSSES, "rec": 1.0}),
            "dynamics+continue": cls((*dynamics, "continue_head"), {**KL_LOSSES, "con": 1.0}),
            "all": cls(WorldModel.PARTS, {**KL_LOSSES, "rec": 1.0, "rew": 1.0, "con": 1.0}),
            "none": cls((), {}),
        }
        if name not in presets:
            raise ValueError(f"unknown freeze preset {name!r}; choose one of {sorted(presets)}")
        return presets[name]

    @classmethod
    def resolve(cls, spec: str | FreezePolicy) -> FreezePolicy:
        if not isinstance(spec, (str, FreezePolicy)):
            raise TypeError(f"freeze={spec!r} must be a preset name or a FreezePolicy")
        return cls.preset(spec) if isinstance(spec, str) else spec

    def without_reward(self) -> FreezePolicy:
        """The same policy with nothing that needs a reward: no reward loss, reward head frozen."""
        losses = {k: v for k, v in self.losses.items() if k != "rew"}
        return FreezePolicy(tuple(p for p in self.trainable if p != "reward_head"), losses)

    def modules(self, world_model: WorldModel) -> list[torch.nn.Module]:
        return [world_model.get_submodule(name) for name in self.trainable]

    def apply(self, world_model: WorldModel) -> list[torch.nn.Parameter]:
        """Freeze every world-model parameter outside ``trainable``; returns the trainable ones."""
        world_model.requires_grad_(False)
        params: list[torch.nn.Parameter] = []
        for module in self.modules(world_model):
            module.requires_grad_(True)
            params.extend(module.parameters())
        return params


class RewardFreeEnv(gym.Wrapper):
    """Withholds the reward of a single Gymnasium env: it is never read and NaN is returned in its
    place. Adaptation puts it below SB3's ``Monitor``, which then counts episode lengths and times
    without touching the reward."""

    def step(self, action):
        obs, _withheld, terminated, truncated, info = self.env.step(action)
        return obs, float("nan"), terminated, truncated, info


class RewardFreeVecEnv(VecEnvWrapper):
    """Withholds rewards: the wrapped env's reward is never read, NaN is returned in its place,
    and episode returns are removed from the infos, so no reward can reach the agent."""

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, _withheld, dones, infos = self.venv.step_wait()
        for info in infos:
            episode = info.get("episode")
            if episode is not None:
                info["episode"] = {k: v for k, v in episode.items() if k != "r"}
        return obs, np.full(self.num_envs, np.nan, np.float32), dones, infos


class UpdateCounter(BaseCallback):
    """Counts the gradient updates of one ``learn``, ``adapt`` or ``reward_free_adapt`` run in
    ``updates``. Adaptation restores the model's own ``_n_updates`` when it ends, so it cannot
    tell afterwards how many updates the run made."""

    def __init__(self) -> None:
        super().__init__()
        self.updates = 0
        self._start = 0

    def _on_training_start(self) -> None:
        self._start = self.model._n_updates

    def _on_step(self) -> bool:
        self.updates = self.model._n_updates - self._start
        return True

    def _on_training_end(self) -> None:
        self.updates = self.model._n_updates - self._start


def control_dt(env: VecEnv) -> float | None:
    """Seconds of interaction per env step, from the env's ``control_dt``, or None if unknown."""
    direct = getattr(env, "control_dt", None)
    if direct is None:
        try:
            direct = env.get_attr("control_dt", indices=[0])[0]
        except (AttributeError, TypeError):
            return None
    return check_real("the env's control_dt", direct, 0.0, low_open=True)


def steps_for(env: VecEnv, minutes: float | None, steps: int | None) -> int:
    """Env steps per world for ``minutes`` of interaction (``steps`` wins when given)."""
    if steps is not None:
        return check_int("steps", steps, 1)
    minutes = check_real("minutes", minutes, 0.0, low_open=True)
    dt = control_dt(env)
    if dt is None:
        raise ValueError("the env exposes no control_dt, so minutes cannot become steps: pass steps= instead")
    return max(1, round(minutes * 60.0 / dt))
