"""Task progress against interaction time, for every agent of the paper's protocol.

The paper scores its four agents (zero-shot, retrained from scratch, privileged and reward-free
adaptation) by the normalised task progress ``info["progress"]`` over the minutes of interaction
after a failure. An episode scores the env's own statistic ``info["episode"]["progress"]`` when it
reports one (the mean of the per-step progress, or for ``Screwdriving-v0`` its final value), else the
mean of its per-step progress, or its return when the env reports no progress.
:class:`ProgressCallback` records these scores while an agent learns or adapts,
:func:`track_progress` while a fixed policy acts (the zero-shot agent), and
:func:`evaluate_progress` scores a policy on fresh episodes. :class:`PeriodicEvaluation` scores
the deterministic policy on fresh episodes at evenly spaced times of a window while it adapts:
curves that measure the policy, not the exploring episodes it happens to play.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_dreamer.adaptation import control_dt as env_control_dt
from sb3_dreamer.adaptation import steps_for


@dataclass(frozen=True)
class EpisodeScore:
    """One finished episode: when it ended (env steps per world, minutes) and its score."""

    steps: int
    minutes: float
    score: float


class ProgressTracker:
    """Scores the episodes of a VecEnv as they finish, stamped with the interaction time.

    :param n_envs: number of worlds of the env.
    :param control_dt: seconds per env step; None leaves ``minutes`` NaN (steps are always kept).
    """

    def __init__(self, n_envs: int, control_dt: float | None) -> None:
        self.n_envs = n_envs
        self.control_dt = control_dt
        self.episodes: list[EpisodeScore] = []
        self._sum = np.zeros(n_envs)
        self._len = np.zeros(n_envs, np.int64)
        self._metric: str | None = None

    @property
    def metric(self) -> str | None:
        """``"progress"`` or ``"return"``, fixed by the first step seen; None before it."""
        return self._metric

    def update(self, infos: list[dict], rewards: np.ndarray, dones: np.ndarray, steps: int) -> None:
        """Account one vector step; ``steps`` is the env steps per world taken so far."""
        if self._metric is None:
            self._metric = "progress" if "progress" in infos[0] else "return"
        if self._metric == "progress":
            values = np.fromiter((info["progress"] for info in infos), np.float64, self.n_envs)
        else:
            values = np.asarray(rewards, np.float64).reshape(self.n_envs)
        self._sum += values
        self._len += 1
        minutes = np.nan if self.control_dt is None else steps * self.control_dt / 60.0
        for i in np.flatnonzero(dones):
            score = self._episode_score(i, infos[i])
            if not np.isfinite(score):
                raise ValueError(
                    f"episode score is {score}: the env reports no info['progress'] and its rewards are "
                    "withheld or not finite (reward-free adaptation hides them); give the env an "
                    "info['progress'] or score it with evaluate_progress on an eval env"
                )
            self.episodes.append(EpisodeScore(int(steps), float(minutes), float(score)))
        self._sum[dones] = 0.0
        self._len[dones] = 0

    def _episode_score(self, i: int, info: dict) -> float:
        """The env's own episode statistic when it has one, else the accumulated one."""
        episode = info.get("episode") or {}
        if self._metric == "progress":
            return float(episode.get("progress", self._sum[i] / self._len[i]))
        return float(episode.get("r", self._sum[i]))

    def scores(self) -> np.ndarray:
        return np.array([e.score for e in self.episodes])


class ProgressCallback(BaseCallback):
    """SB3 callback that scores the episodes an agent plays while it learns or adapts.

    Works with ``learn`` (retrained from scratch), ``adapt`` and ``reward_free_adapt``: under
    reward-free adaptation only ``info["progress"]`` can score episodes, since rewards are withheld.
    ``callback.tracker.episodes`` holds the :class:`EpisodeScore` records.

    :param control_dt: seconds per env step; by default the env's ``control_dt``.
    """

    def __init__(self, control_dt: float | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self._control_dt = control_dt
        self.tracker: ProgressTracker | None = None

    def _on_training_start(self) -> None:
        env = self.training_env
        dt = self._control_dt if self._control_dt is not None else env_control_dt(env)
        self.tracker = ProgressTracker(env.num_envs, dt)

    def _on_step(self) -> bool:
        assert self.tracker is not None
        before = len(self.tracker.episodes)
        steps = self.num_timesteps // self.tracker.n_envs
        self.tracker.update(self.locals["infos"], self.locals["rewards"], self.locals["dones"], steps)
        if self.verbose and len(self.tracker.episodes) > before:
            last = self.tracker.episodes[-1]
            print(f"step {last.steps:>8d}  minute {last.minutes:7.2f}  {self.tracker.metric} {last.score:.3f}")
        return True


def _as_vec_env(env: GymEnv) -> VecEnv:
    return env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])


def _play(model: BaseAlgorithm, venv: VecEnv, tracker: ProgressTracker, steps: int,
          deterministic: bool) -> Iterator[int]:
    """Run ``model`` (recurrent state included) on ``venv`` for up to ``steps`` steps per world,
    scoring them in ``tracker``; yields the step count after each step."""
    obs, state = venv.reset(), None
    starts = np.ones(venv.num_envs, bool)
    for step in range(1, steps + 1):
        actions, state = model.predict(obs, state, starts, deterministic=deterministic)
        obs, rewards, starts, infos = venv.step(actions)
        tracker.update(infos, rewards, starts, step)
        yield step


def track_progress(
    model: BaseAlgorithm,
    env: GymEnv,
    minutes: float | None = None,
    *,
    steps: int | None = None,
    deterministic: bool = False,
    control_dt: float | None = None,
) -> ProgressTracker:
    """Run ``model`` unchanged on ``env`` for ``minutes`` (or ``steps`` per world) and score its episodes.

    This is how the zero-shot agent is tracked: the same interaction time as the adapting agents,
    with no learning. ``model`` is any SB3 algorithm; recurrent ones get their state back.
    """
    venv = _as_vec_env(env)
    per_world = steps_for(venv, minutes, steps)
    dt = control_dt if control_dt is not None else env_control_dt(venv)
    tracker = ProgressTracker(venv.num_envs, dt)
    for _ in _play(model, venv, tracker, per_world, deterministic):
        pass
    return tracker


def evaluate_progress(
    model: BaseAlgorithm,
    env: GymEnv,
    n_episodes: int = 10,
    *,
    deterministic: bool = True,
    max_steps: int = 1_000_000,
) -> np.ndarray:
    """Scores of the first ``n_episodes`` episodes ``model`` finishes on ``env`` (progress or return).

    With several worlds the episodes that finish first are kept, as in SB3's ``evaluate_policy``
    this favours short episodes; use one world for an unbiased score.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be positive, got {n_episodes}")
    venv = _as_vec_env(env)
    tracker = ProgressTracker(venv.num_envs, env_control_dt(venv))
    for _ in _play(model, venv, tracker, max_steps, deterministic):
        if len(tracker.episodes) >= n_episodes:
            return tracker.scores()[:n_episodes]
    raise RuntimeError(f"only {len(tracker.episodes)} of {n_episodes} episodes finished in {max_steps} steps")


@dataclass(frozen=True)
class EvaluationPoint:
    """The deterministic policy's scores on fresh episodes after ``steps`` env steps per world of a
    window (``minutes`` of interaction)."""

    steps: int
    minutes: float
    scores: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.scores))


class PeriodicEvaluation(BaseCallback):
    """SB3 callback that scores the deterministic policy on ``eval_env`` at ``points + 1`` evenly
    spaced times of a window of ``total_steps`` env steps per world: before the first step, then
    every ``total_steps / points`` steps, the last at the window's end.

    Each evaluation plays ``n_episodes`` fresh episodes (:func:`evaluate_progress`; give
    ``eval_env`` that many worlds to play them at once). It runs under a forked torch RNG, so the
    adapting run draws the same random numbers with or without it. ``callback.points`` holds the
    :class:`EvaluationPoint` records.

    :param control_dt: seconds per env step of the training env; by default its ``control_dt``.
    """

    def __init__(self, eval_env: GymEnv, total_steps: int, points: int = 8, n_episodes: int = 20,
                 control_dt: float | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if points < 1 or total_steps < points:
            raise ValueError(f"need 1 <= points <= total_steps, got points={points}, total_steps={total_steps}")
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be positive, got {n_episodes}")
        self.eval_env = _as_vec_env(eval_env)
        self.due = np.linspace(0, total_steps, points + 1).round().astype(int)
        self.n_episodes = n_episodes
        self._control_dt = control_dt
        self.points: list[EvaluationPoint] = []
        self._start = 0
        self._dt = float("nan")

    def _evaluate(self, steps: int) -> None:
        devices = [self.model.device] if self.model.device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            scores = evaluate_progress(self.model, self.eval_env, self.n_episodes, deterministic=True)
        point = EvaluationPoint(steps, steps * self._dt / 60.0, tuple(float(x) for x in scores))
        self.points.append(point)
        if self.verbose:
            print(f"evaluation at step {steps:>8d} (minute {point.minutes:7.2f}): progress {point.mean:.3f}")

    def _on_training_start(self) -> None:
        env = self.training_env
        self._dt = self._control_dt if self._control_dt is not None else (env_control_dt(env) or float("nan"))
        self._start = self.num_timesteps
        self.points = []
        self._evaluate(0)

    def _on_step(self) -> bool:
        steps = (self.num_timesteps - self._start) // self.training_env.num_envs
        if len(self.points) < len(self.due) and steps >= self.due[len(self.points)]:
            self._evaluate(steps)
        return True

    def _on_training_end(self) -> None:
        if len(self.points) < len(self.due):  # a window cut short: score where it stopped
            self._evaluate((self.num_timesteps - self._start) // self.training_env.num_envs)
