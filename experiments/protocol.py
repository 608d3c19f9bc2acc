"""The presets of the examples: ``quick`` (the toy, minutes), ``cpu`` (the Newton tasks on a 2-core CPU,
hours) and ``paper`` (the paper's protocol, GPUs)."""

from __future__ import annotations

from dataclasses import dataclass, field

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
    #: The actor-critic's learning rate while adapting; None keeps the pre-trained agent's.
    actor_critic_lr: float | None = None
    freeze: str = "dynamics"
    action_noise: float = 0.02
    #: Weight of the KL from the pre-trained actor for the policy-anchored reward-free agent (ours;
    #: 10 kept the shipped traversal agent from collapsing, where every unanchored run lost half).
    policy_anchor: float = 10.0
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    #: Deterministic evaluations of each adapting agent: at the window's start, then ``eval_points``
    #: evenly spaced times to its end, each on ``eval_episodes`` fresh worlds of the broken robot.
    eval_points: int = 8
    eval_episodes: int = 20
    task_config: dict[str, dict] = field(default_factory=dict)
    demonstrations: dict[str, int] = field(default_factory=dict)
    demonstration_noise: dict[str, float] = field(default_factory=dict)

    def model_for(self, task: str) -> dict:
        """The model's keyword arguments for ``task``: ``model`` with ``task_config[task]`` over its config."""
        model = dict(self.model)
        model["config"] = {**model.get("config", {}), **self.task_config.get(task, {})}
        return model


#: Ours, for a laptop CPU: the toy ``PointReach`` with its motor reversed, pre-trained on its
#: randomised worlds. Departures from the paper, each needed to show the method within minutes:
#: the CPU model preset (``presets.CPU``: debug widths, learning rate 1e-3, ratio 256) for
#: pre-training; adaptation runs 1 minute of interaction (600 steps at 10 Hz) at a training ratio
#: of 512 instead of 60 minutes at 2048, with the world model at the pre-training rate (1e-3:
#: 1.2 K updates leave no room for the paper's 10x lower rate), and reward-free adaptation uses
#: the ``anchored`` freeze policy: the paper's ``dynamics`` plus the reconstruction loss through
#: the frozen decoder. With the KL alone the debug model's state drifts where its frozen heads
#: misread it, and two of three seeds end up pushing into the wall
#: (``docs/results/paper_comparison.md``, on the PointReach toy).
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

#: Ours, for the three Newton tasks on a 2-core CPU (one torch thread; the update bounds the run:
#: the tasks simulate at ~1 M env-steps/s for orbital navigation). Departures from the paper, each
#: measured on ``OrbitalNavigation-v0`` (docs/results/pretraining.md):
#:   - size1m widths with batch 8 x 32 and imagination from the last 8 of 32 posterior states:
#:     ~4x cheaper updates than 16 x 64 from every state; noisier gradients, fewer imagined starts.
#:     The ``debug`` widths of ``presets.CPU`` are ~1.5x cheaper still but too small for 39-D
#:     observations and 12 thrusters.
#:   - 32 worlds at ratio 16 instead of 512 at 32: 16 env steps per update, so the replay stays
#:     fresh while the update is the bottleneck (the simulation is nearly free).
#:   - learning rate 3e-4 with the recipe's 1000-update warm-up instead of 4e-5: a CPU run makes
#:     tens of thousands of updates, not the paper's ~600 K.
#:   - ``actor_max_std=0.4`` instead of 1.0: the actor starts at std 0.36 instead of 0.89, so early
#:     thrust commands rarely saturate (the setting PPO needed too, ``experiments/ppo_baseline.py``);
#:     with the recipe's bound the craft tumbles away and the replay holds little tracking.
#:   - compiled loops (``compile=True``), about 20% faster on the CPU after a minute of compiling.
#: Adaptation, on one broken world: the paper's 60 minutes of interaction, at ratio 128 instead
#: of 2048 (with batch 8 x 32 that is one update per two env steps, 18 K updates at 10 Hz, about an
#: hour of one core, where the paper's 60 min at 2048 make two per step); the world model at 3e-5, a tenth
#: of the pre-training rate as in the paper (4e-6 against 4e-5); noise 0.02 as in the paper. The
#: actor-critic adapts at 3e-5, a tenth of the protocol's pre-training rate and near the recipe's
#: (the paper adapts at its pre-training rates): at 3e-4 the privileged traversal agent fell from
#: 0.45 (zero-shot) to 0.16 within the first episode, and with 3e-5 it rose to 0.66 (seed 0,
#: ``docs/results/paper_comparison.md``).
#: (The earlier comparison's 10-minute windows could not show the paper's late decay, after 30-40 min.)
#: Traversal and screwdriving, two more departures (``task_config``, ``demonstrations``):
#:   - the actor's std bounded to [0.05, 0.15] (traversal) and [0.001, 0.05] (screwdriving) instead
#:     of [0.1, 0.4]: exploration noise forfeits both rewards. Gaussian noise on the scripted
#:     rover's actions takes its reward from 0.87 a step to 0.61 at std 0.2 and 0.31 at 0.36 (a
#:     parked rover earns 0.64). The scripted screwdriver, whose tip had to stay inside the 0.5 mm
#:     mouth of the socket of then (``scripted_screwdriver.EARLIER_SOCKET``), seated 0.98 of the
#:     bolt travel in the examples' envs (10 Hz, 1 cm per unit action), 0.97 under noise of std
#:     0.001 and 0.13 under 0.01 (8 worlds, ``python
#:     -m experiments.scripted_screwdriver --seconds 15 --decimation 50 --action-scale 0.01
#:     --action-noise 0.01 --worlds 8 --seed 12345 --earlier-socket --align-tolerance 0.5``).
#:   - the first 48 K env steps are the scripted controller's (``experiments/task_baselines.py``;
#:     traversal's and orbital navigation's with noise 0.05, which costs them nothing), trained on
#:     at the usual ratio: the replay then holds states a competent policy reaches, which an agent
#:     exploring from scratch reached in none of the tasks within 260 K steps (traversal parks:
#:     SRB's reward pays a parked rover 73% of the scripted return; screwdriving earns nothing
#:     until the tip is inside the socket (then 1 mm wide); on the pose-tracking orbital task, progress
#:     stayed at 0.001-0.010 for 408 K steps, ``docs/tasks/orbital_navigation.md``).
#:     On traversal the actor never copies them: it learns in imagination as usual, from replay
#:     states that include theirs. The cost: the agent is not learned from scratch, as the paper's.
#:   - screwdriving also clones the demonstrated actions (``scale_bc=1``: the actor's negative
#:     log-likelihood of them, beside its imagination loss, for as long as they are in the replay).
#:     Without cloning (and at 10 cm per unit action, std at least 0.01) a 120 K-step run never
#:     turned the bolt: its own actions were far noisier than the scripted controller survives,
#:     so imagination alone never found the socket.
#: Reward-free adaptation uses our ``anchored`` freeze: on the shipped orbital agent (which the
#: failure barely hurts) the paper's ``dynamics`` (KL only) took progress from 0.73 to 0.33 in the
#: window and made the world model's predictions worse; ``anchored`` lost less (0.64, above
#: ``dynamics`` on each of three seeds) and improved the predictions. On traversal both collapse
#: on three seeds, ``anchored`` further (docs/results/paper_comparison.md);
#: ``reproduce_paper.py`` runs both.
CPU = Protocol(
    tasks=("OrbitalNavigation-v0", "PlanetaryTraversal-v0", "Screwdriving-v0"),
    model=dict(size="size1m", batch_size=8, batch_length=32, train_ratio=16.0, learning_rate=3e-4,
               buffer_size=1_000_000, compile=True, config={"imag_last": 8, "actor_max_std": 0.4}),
    pretrain_envs=32,
    pretrain_steps=1_000_000,
    minutes=60.0,
    train_ratio=128.0,
    world_model_lr=3e-5,
    actor_critic_lr=3e-5,
    freeze="anchored",
    task_config={
        "PlanetaryTraversal-v0": {"actor_min_std": 0.05, "actor_max_std": 0.15},
        "Screwdriving-v0": {"actor_min_std": 0.001, "actor_max_std": 0.05, "scale_bc": 1.0},
    },
    demonstrations={"OrbitalNavigation-v0": 48_000, "PlanetaryTraversal-v0": 48_000, "Screwdriving-v0": 48_000},
    demonstration_noise={"OrbitalNavigation-v0": 0.05, "PlanetaryTraversal-v0": 0.05},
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

PROTOCOLS = {"quick": QUICK, "cpu": CPU, "paper": PAPER}


def select_protocol(preset: str) -> Protocol:
    """The protocol named ``preset``; ``quick`` and ``cpu`` also keep torch to one intra-op thread."""
    if preset in ("quick", "cpu"):
        torch.set_num_threads(1)  # small models are launch-bound: more threads only spin
    return PROTOCOLS[preset]
