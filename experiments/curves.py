"""Learning curves of a pre-training run: evaluation rows while an agent learns, and their plot.

:class:`LearningCurve` is an SB3 callback: every ``every`` env steps it scores the deterministic
policy on a separate evaluation env (one episode per world, the same seeded worlds every time),
adds a CSV row (env steps, updates, wall time, evaluation and training return and progress)
and logs the same numbers to TensorBoard. ``eval_return`` sums the rewards the agent is trained
on (scaled where ``experiments/tasks.REWARD_SCALES`` scales them); ``train_return`` is the task's
own return from ``info["episode"]``, unscaled, as SB3 logs it. :func:`plot_curves` draws a CSV
with the task's reference levels (zero action, random action, scripted controller).
"""

from __future__ import annotations

import csv
import io
import pathlib
import time
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_dreamer.evaluation import EvaluationPoint, ProgressTracker
from sb3_dreamer.files import atomic_write

COLUMNS = ("env_steps", "updates", "wall_s", "eval_return", "eval_progress", "train_return", "train_progress")


def evaluate_episodes(model: BaseAlgorithm, env: VecEnv, seed: int) -> tuple[float, float]:
    """Mean return and progress of the first episode of every world of ``env``, deterministic policy."""
    env.seed(seed)
    obs, state = env.reset(), None
    starts = np.ones(env.num_envs, bool)
    tracker = ProgressTracker(env.num_envs, None)
    returns = np.zeros(env.num_envs)
    first_return = np.full(env.num_envs, np.nan)
    first_score = np.full(env.num_envs, np.nan)
    step = 0
    while np.isnan(first_score).any():
        actions, state = model.predict(obs, state, starts, deterministic=True)
        obs, rewards, starts, infos = env.step(actions)
        step += 1
        returns += rewards
        before = len(tracker.episodes)
        tracker.update(infos, rewards, starts, step)
        for world, episode in zip(np.flatnonzero(starts), tracker.episodes[before:]):
            if np.isnan(first_score[world]):
                first_score[world] = episode.score
                first_return[world] = returns[world]
        returns[starts] = 0.0
    return float(first_return.mean()), float(first_score.mean())


class LearningCurve(BaseCallback):
    """Append an evaluation row to ``path`` (CSV) every ``every`` env steps, and at the end.

    :param eval_env: env the deterministic policy is scored on, one episode per world.
    :param path: CSV file, rewritten atomically with each new row.
    :param every: env steps (over all training worlds) between rows.
    :param seed: seed of the evaluation worlds, the same for every row.
    :param resume: continue the rows of an existing ``path`` (a resumed run: rows past the step it
        resumes from are dropped); otherwise an existing non-empty ``path`` is refused, so that two
        runs never share one curve.
    """

    def __init__(self, eval_env: VecEnv, path: pathlib.Path, every: int, seed: int,
                 resume: bool = False, verbose: int = 0) -> None:
        super().__init__(verbose)
        if every < 1:
            raise ValueError(f"every must be a positive number of env steps, got {every}")
        path = pathlib.Path(path)
        if not resume and path.exists() and path.stat().st_size:
            raise FileExistsError(f"{path} already holds a learning curve: resume that run or choose another folder")
        self.eval_env = eval_env
        self.path = path
        self.every = every
        self.seed = seed
        self._next = 0
        self._wall_offset = 0.0
        self._start = 0.0
        self._rows: list[list] = []

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._next = self._after(self.num_timesteps)
        if self.path.exists() and self.path.stat().st_size:
            with self.path.open(newline="") as f:  # a resumed run drops the rows past its checkpoint
                self._rows = [[row[name] for name in COLUMNS] for row in csv.DictReader(f)
                              if int(row["env_steps"]) <= self.num_timesteps]
            self._wall_offset = float(self._rows[-1][2]) if self._rows else 0.0
            self._rewrite()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._write_row()

    def _after(self, steps: int) -> int:
        """The first multiple of ``every`` past ``steps``."""
        return (steps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = self._after(self.num_timesteps)
            self._write_row()
        return True

    def _on_training_end(self) -> None:
        if not self._rows or int(self._rows[-1][0]) < self.num_timesteps:
            self._write_row()

    def _rewrite(self) -> None:
        """Replace the file with the header and every row, atomically (a kill never leaves half a row)."""
        text = io.StringIO()
        writer = csv.writer(text)
        writer.writerow(COLUMNS)
        writer.writerows(self._rows)
        with atomic_write(self.path) as f:
            f.write(text.getvalue().encode())

    def _training_scores(self) -> tuple[float, float]:
        """Mean return and progress of the recent training episodes (SB3's ``ep_info_buffer``)."""
        episodes = list(self.model.ep_info_buffer)
        return _mean_of(episodes, "r"), _mean_of(episodes, "progress")

    def _write_row(self) -> None:
        eval_return, eval_progress = evaluate_episodes(self.model, self.eval_env, self.seed)
        train_return, train_progress = self._training_scores()
        wall = self._wall_offset + time.perf_counter() - self._start
        row = (self.num_timesteps, getattr(self.model, "_n_updates", 0), round(wall, 1),
               eval_return, eval_progress, train_return, train_progress)
        self._rows.append(list(row))
        self._rewrite()
        for name, value in zip(COLUMNS[3:], row[3:]):
            self.logger.record(f"curve/{name}", value)
        if self.verbose:
            print(f"steps {row[0]:>9d}  updates {row[1]:>7d}  wall {wall / 60:6.1f} min  "
                  f"eval return {eval_return:8.2f}  progress {eval_progress:.3f}", flush=True)


def _mean_of(episodes: list[dict], key: str) -> float:
    """Mean of ``key`` over episode infos; NaN when there are none or they lack it."""
    return float(np.mean([e[key] for e in episodes])) if episodes and key in episodes[0] else float("nan")


def read_curve(path: pathlib.Path) -> dict[str, np.ndarray]:
    """The columns of a curve CSV as float arrays."""
    with pathlib.Path(path).open() as f:
        rows = list(csv.DictReader(f))
    return {name: np.array([float(r[name]) for r in rows]) for name in COLUMNS}


def plot_curves(path: pathlib.Path, curves: Mapping[str, pathlib.Path], levels: Mapping[str, float],
                title: str) -> None:
    """Evaluation progress against env steps and wall time, one line per curve CSV, with levels."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=120, sharey=True)
    for name, csv_path in curves.items():
        rows = read_curve(csv_path)
        axes[0].plot(rows["env_steps"], rows["eval_progress"], marker=".", label=name)
        axes[1].plot(rows["wall_s"] / 3600.0, rows["eval_progress"], marker=".", label=name)
    for ax in axes:
        for (name, value), color in zip(levels.items(), ("tab:gray", "tab:red", "tab:green")):
            ax.axhline(value, color=color, ls="--", lw=1, label=name)
        ax.set_ylim(-0.02, 1.02)  # levels at 0 and 1 stay visible
        ax.grid(alpha=0.3)
    axes[0].set(xlabel="env steps (all worlds)", ylabel="task progress (deterministic policy)")
    axes[1].set(xlabel="wall time [h]")
    axes[1].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_adaptation(path: pathlib.Path, episodes, references: Mapping[str, np.ndarray], minutes: float,
                    title: str) -> None:
    """Episode progress while adapting (each episode and a running mean), with the scores of the
    reference agents as lines: the quickstarts' figure."""
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    t = np.array([e.minutes for e in episodes])
    score = np.array([e.score for e in episodes])
    ax.plot(t, score, ".", alpha=0.3, color="tab:green", label="reward-free, each episode")
    width = max(5, len(score) // 15)
    smooth = np.convolve(score, np.ones(width) / width, mode="valid")
    ax.plot(t[width - 1:], smooth, color="tab:green", lw=2, label=f"reward-free, mean of {width}")
    for (name, values), color in zip(references.items(), ("tab:blue", "tab:red")):
        ax.axhline(values.mean(), color=color, ls="--", label=name)
    ax.set(xlabel="interaction time after the failure [min]", ylabel="task progress", xlim=(0, minutes),
           ylim=(0, 1), title=title)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_evaluations(path: pathlib.Path, curves: Mapping[str, Sequence[EvaluationPoint]],
                     levels: Mapping[str, float], minutes: float, title: str) -> None:
    """Each adapting agent's evaluations against interaction time (mean, with a band of one
    standard error over the episodes), with the reference levels as dashed lines: the quickstart's
    figure."""
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    for (name, points), color in zip(curves.items(), ("tab:green", "tab:blue", "tab:purple")):
        t = np.array([p.minutes for p in points])
        scores = [np.asarray(p.scores, dtype=float) for p in points]
        mean = np.array([s.mean() for s in scores])
        error = np.array([s.std() / np.sqrt(s.size) for s in scores])
        ax.plot(t, mean, marker="o", color=color, lw=2, label=name)
        ax.fill_between(t, mean - error, mean + error, color=color, alpha=0.2, lw=0)
    for (name, level), color in zip(levels.items(), ("black", "tab:red")):
        ax.axhline(level, color=color, ls="--", lw=1, label=f"{name} ({level:.2f})")
    ax.set(xlabel="interaction time after the failure [min]", ylabel="progress, deterministic policy",
           xlim=(0, minutes), ylim=(0, 1))
    ax.set_title(f"{title}; bands: 1 s.e. over episodes", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
