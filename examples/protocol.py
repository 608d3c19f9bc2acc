"""The two presets of the examples: ``quick`` (a CPU, minutes) and ``paper`` (the paper's protocol)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sb3_dreamer import presets


@dataclass(frozen=True)
class Protocol:
    """Everything the examples need: pre-training, adaptation, seeds and the tasks."""

    tasks: tuple[str, ...]
    model: dict
    pretrain_envs: int
    pretrain_steps: int
    minutes: float
    train_ratio: float
    world_model_lr: float
    freeze: str = "dynamics"
    action_noise: float = 0.02
    seeds: tuple[int, ...] = (0, 1, 2)
    curve_points: int = 12


#: Ours, for a laptop CPU: the toy ``PointReach`` with its motor reversed, pre-trained on its
#: randomised worlds. Departures from the paper, each needed to show the method within minutes:
#: the CPU model preset (``presets.CPU``: debug widths, learning rate 1e-3, ratio 256) for
#: pre-training; adaptation runs 1 minute of interaction (600 steps at 10 Hz) at a training ratio
#: of 512 instead of 60 minutes at 2048, with the world model at the pre-training rate (1e-3:
#: 1.2 K updates leave no room for the paper's 10x lower rate), and reward-free adaptation uses
#: the ``anchored`` freeze policy: the paper's ``dynamics`` plus the reconstruction loss through
#: the frozen decoder. With the KL alone the debug model's state drifts where its frozen heads
#: misread it, and two of three seeds end up pushing into the wall (README, "Reward-free
#: adaptation on the toy, measured").
QUICK = Protocol(
    tasks=("PointReach",),
    model=dict(presets.CPU),
    pretrain_envs=1,
    pretrain_steps=3000,
    minutes=1.0,
    train_ratio=512.0,
    world_model_lr=1e-3,
    freeze="anchored",
)

#: The paper: size1m, 20 M pre-training steps at ratio 32 on 512 randomised worlds; 60 minutes
#: of reward-free interaction on one broken world at ratio 2048, world-model rate 4e-6, noise 0.02.
PAPER = Protocol(
    tasks=("PlanetaryTraversal-v0", "OrbitalNavigation-v0", "Screwdriving-v0"),
    model={**presets.PAPER},
    pretrain_envs=512,
    pretrain_steps=20_000_000,
    minutes=60.0,
    train_ratio=2048.0,
    world_model_lr=4e-6,
)

PROTOCOLS = {"quick": QUICK, "paper": PAPER}


def select_protocol(preset: str) -> Protocol:
    """The protocol named ``preset``; ``quick`` also keeps torch to one intra-op thread."""
    if preset == "quick":
        torch.set_num_threads(1)  # the debug model is launch-bound: more threads only spin
    return PROTOCOLS[preset]
