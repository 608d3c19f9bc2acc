"""The tasks the examples run, nominal or broken, as SB3 VecEnvs.

``PointReach`` (:mod:`experiments.toy`) is a CPU-sized stand-in with a known morphological failure
(its motor is wired backwards), so the method can be seen in minutes; the three Newton tasks are
the paper's, each with its failure mode.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from experiments.toy import PointReach

#: Task name -> its failure mode (the paper's, for the Newton tasks).
DEGRADATIONS = {
    "PointReach": "reversed_motor",
    "OrbitalNavigation-v0": "thruster_failure",
    "PlanetaryTraversal-v0": "wheel_failure",
    "Screwdriving-v0": "tool_misalignment",
}


#: Task name -> the options (``make_vec_env`` config fields) every env of the examples runs with.
#: Traversal and screwdriving act at 6.25 Hz (decimation 8, 750 steps) and 10 Hz (decimation 50,
#: 150 steps) instead of 25 and 50 Hz, episodes as long in seconds: DreamerV3's usual action
#: repeat. At the tasks' own rates the 15-step imagination horizon spans 0.6 s and 0.3 s, too
#: short to see a turn off the line or a descent into the socket (a 240 K-step traversal run at
#: 25 Hz never corrected its heading). Traversal also observes its joints (``proprio="joints"``,
#: as the scripted controller does): its steering and suspension actions move relative targets,
#: so with SRB's IMU alone the angles commanded so far are hidden state (a 220 K-step run at
#: 6.25 Hz with the IMU alone drove constant actions and turned off its line within 40 s). The
#: cost: a seized wheel shows in the joint readings, so the failure is easier to see than with
#: the paper's observations. Screwdriving moves its TCP command by 1 cm and 0.01 rad per unit
#: action (``action_scale=0.01``) instead of 10 cm and 0.1 rad: the scripted screwdriver's steps
#: (at most 2 mm and 0.03 rad) were 0.02 of the action range, below the 0.01 lowest std the
#: actor explores with and the ~0.003 error a cloned actor made (teacher-forced, after 3 K
#: updates): a run at 0.1 never turned the bolt. The cost: 0.01 rad per step at most, so a
#: tool 0.5 rad off takes 5 s to align; the scripted screwdriver still seats every bolt.
TASK_OPTIONS: dict[str, dict] = {
    "PlanetaryTraversal-v0": {"decimation": 8, "episode_steps": 750, "proprio": "joints"},
    "Screwdriving-v0": {"decimation": 50, "episode_steps": 150, "action_scale": 0.01},
}

#: Task name -> the factor the agents' rewards are multiplied by. Screwdriving-v0 divides its
#: reward by SRB's normaliser times the episode length, so a step earns ~4e-5 at the start and
#: ~5e-3 at the socket: below what the reward head's two-hot bins (nearest to zero: +-0.17)
#: resolve. At 100 times the 150-step episode those are 0.6 and 70 a step (at the episode length
#: alone, x750 at 50 Hz and x150 at 10 Hz, runs of 75 K and 40 K steps scored below zero action).
REWARD_SCALES = {"Screwdriving-v0": 15_000.0}


class ScaledReward(VecEnvWrapper):
    """Multiplies the rewards the agent sees by ``scale``; ``info["episode"]`` keeps the task's
    own return, as SB3's ``Monitor`` under ``VecNormalize`` does."""

    def __init__(self, venv: VecEnv, scale: float) -> None:
        super().__init__(venv)
        if not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"reward scale must be positive and finite, got {scale}")
        self.scale = scale

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * self.scale, dones, infos


#: Task name -> observation key -> ``(start, stop, factor)`` spans the agent sees multiplied.
#: Screwdriving's socket and seat offsets are metres that matter at the millimetre (the tip must
#: land within 2.1 mm of the socket's axis; the bolt travels 3.75 mm) beside tool forces of several newtons, so
#: the reconstruction loss (MSE on symlog inputs) barely notices a millimetre: the TCP->socket
#: position is shown in centimetres and the bolt->seated position in millimetres.
OBSERVATION_SCALES: dict[str, dict[str, tuple[tuple[int, int, float], ...]]] = {
    "Screwdriving-v0": {"state": ((0, 3, 100.0), (9, 12, 1000.0))},
}


def span_factors(size: int, spans: tuple[tuple[int, int, float], ...]) -> np.ndarray:
    """Per-entry factors of a ``size``-long observation from ``(start, stop, factor)`` spans."""
    factor = np.ones(size, np.float32)
    for start, stop, value in spans:
        if not (np.isfinite(value) and value > 0) or not 0 <= start < stop <= size:
            raise ValueError(f"bad observation scale span {(start, stop, value)} for an observation of size {size}")
        factor[start:stop] = value
    return factor


class ScaledObservation(VecEnvWrapper):
    """Multiplies spans of Dict observations by fixed factors (``OBSERVATION_SCALES``' form), in
    every observation the agent sees: resets, steps and the infos' ``terminal_observation``."""

    def __init__(self, venv: VecEnv, spans: dict[str, tuple[tuple[int, int, float], ...]]) -> None:
        space = venv.observation_space
        if not isinstance(space, spaces.Dict) or not set(spans) <= set(space.spaces):
            raise ValueError(f"observation scales for {sorted(spans)} need a Dict observation space with those "
                             f"keys, got {space}")
        self.factors = {key: span_factors(space[key].shape[-1], key_spans) for key, key_spans in spans.items()}
        scaled = spaces.Dict({key: spaces.Box(sub.low * self.factors[key], sub.high * self.factors[key], sub.shape,
                                              sub.dtype) if key in self.factors else sub
                              for key, sub in space.spaces.items()})
        super().__init__(venv, observation_space=scaled)

    def scale(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: v * self.factors[k] if k in self.factors else v for k, v in obs.items()}

    def unscale(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The task's own observations back from scaled ones (for a controller written for them)."""
        return {k: v / self.factors[k] if k in self.factors else v for k, v in obs.items()}

    def reset(self):
        return self.scale(self.venv.reset())

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self.scale(info["terminal_observation"])
        return self.scale(obs), rewards, dones, infos


def make_env(task: str, broken: bool, num_envs: int = 1, seed: int | None = None,
             randomize: bool = True, device: str | None = None, **options) -> VecEnv:
    """``num_envs`` worlds of ``task`` with its ``TASK_OPTIONS`` (``options`` override them), its
    failure mode when ``broken``, rewards scaled by ``REWARD_SCALES`` and observations by
    ``OBSERVATION_SCALES``.

    Tasks are randomised (pre-training) unless ``randomize`` is False; the paper adapts on
    one nominal-physics world, so examples pass ``randomize=False`` with ``broken=True``.
    """
    if task not in DEGRADATIONS:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(DEGRADATIONS)}")
    if task == "PointReach":
        if options:
            raise ValueError(f"PointReach takes no task options, got {sorted(options)}")
        gain = -0.3 if broken else 0.3
        env = DummyVecEnv([lambda: PointReach(gain, randomize)] * num_envs)
        env.seed(seed)
        return env
    from newton_tasks import make_vec_env

    env = make_vec_env(task, num_envs=num_envs, device=device, seed=seed, randomize=randomize,
                       degradation=DEGRADATIONS[task] if broken else None, **{**TASK_OPTIONS.get(task, {}), **options})
    if task in OBSERVATION_SCALES:
        env = ScaledObservation(env, OBSERVATION_SCALES[task])
    return ScaledReward(env, REWARD_SCALES[task]) if task in REWARD_SCALES else env


def observation_scaler(env: VecEnv) -> ScaledObservation | None:
    """The :class:`ScaledObservation` among ``env``'s wrappers, or None when it has none."""
    while env is not None and not isinstance(env, ScaledObservation):
        env = getattr(env, "venv", None)
    return env


def in_task_units(demonstrator: Callable, env: VecEnv) -> Callable:
    """``demonstrator(obs, episode_starts)``, written for the task's own observations, acting on
    ``env``'s (which a :class:`ScaledObservation` may have scaled)."""
    scaler = observation_scaler(env)
    if scaler is None:
        return demonstrator
    return lambda obs, episode_starts: demonstrator(scaler.unscale(obs), episode_starts)
