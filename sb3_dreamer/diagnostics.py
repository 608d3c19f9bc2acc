"""World-model diagnostics: open-loop prediction against real trajectories.

The world model reads ``context`` steps of a real trajectory through the posterior, then imagines
``horizon`` more steps from the prior alone, fed the actions that were really taken, and decodes
each step. Its error against what really happened, per observation key and per step of the
horizon, shows how far ahead the model can be trusted, and whether adaptation to a broken robot
has taught the dynamics the new motion. :func:`collect_trajectories` records trajectories with the
model's own policy, :func:`open_loop_prediction` scores them, and :class:`OpenLoopCallback` logs
the scores while ``learn``, ``reward_free_adapt`` or ``adapt`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_dreamer.distributions import mode_onehot
from sb3_dreamer.validation import check_int
from sb3_dreamer.world_model import Latent

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from sb3_dreamer.dreamer import DreamerV3


@dataclass
class Trajectories:
    """``N`` real sequences of ``T`` steps that stay inside one episode each.

    ``obs[key]`` is ``(N, T, dim)`` (flattened as the policy sees it) and ``actions`` ``(N, T, A)``
    the normalised agent actions (``[-1, 1]`` boxes or one-hot), ``actions[:, t]`` taken at
    ``obs[:, t]``. A sequence may start mid-episode: the world model reads each from a fresh state.
    """

    obs: dict[str, np.ndarray]
    actions: np.ndarray

    @property
    def length(self) -> int:
        return int(self.actions.shape[1])

    def __len__(self) -> int:
        return int(self.actions.shape[0])


@dataclass
class OpenLoopPrediction:
    """Decoded predictions against the real observations, per key ``(N, context + horizon, dim)``
    (``(N, context + horizon, C, H, W)`` for an image key, in its stored range).

    The first ``context`` steps are posterior reconstructions, the rest open-loop predictions.
    """

    context: int
    horizon: int
    predicted: dict[str, np.ndarray]
    actual: dict[str, np.ndarray]

    @property
    def error(self) -> dict[str, np.ndarray]:
        """Per key, the mean absolute error (observation units) at open-loop steps 1..horizon, ``(horizon,)``."""
        c = self.context
        errors = {k: np.abs(self.predicted[k][:, c:] - self.actual[k][:, c:]) for k in self.actual}
        return {k: e.mean(axis=(0, *range(2, e.ndim))) for k, e in errors.items()}

    @property
    def mean_error(self) -> dict[str, float]:
        """Per key, the error averaged over the whole horizon."""
        return {k: float(v.mean()) for k, v in self.error.items()}

    def plot(self, sequence: int = 0, max_dims: int = 6) -> Figure:
        """One panel per key: the first ``max_dims`` dimensions of one sequence, real (solid) against
        predicted (dashed), with the end of the context marked; the last panel is the error per horizon."""
        import matplotlib.pyplot as plt

        keys = list(self.actual)
        fig, axes = plt.subplots(len(keys) + 1, 1, figsize=(7, 2.4 * (len(keys) + 1)), squeeze=False)
        steps = np.arange(self.context + self.horizon)
        for ax, key in zip(axes[:-1, 0], keys):
            for d in range(min(max_dims, self.actual[key].shape[-1])):
                line, = ax.plot(steps, self.actual[key][sequence, :, d], lw=1.2)
                ax.plot(steps, self.predicted[key][sequence, :, d], "--", lw=1.2, color=line.get_color())
            ax.axvline(self.context - 0.5, color="k", lw=0.8)
            ax.set_title(f"{key}: real (solid) and predicted (dashed); open loop right of the line", fontsize=9)
        ax = axes[-1, 0]
        for key, err in self.error.items():
            ax.plot(np.arange(1, self.horizon + 1), err, label=key)
        ax.set_xlabel("open-loop step")
        ax.set_ylabel("mean abs error")
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig


def _as_vec_env(env: GymEnv) -> VecEnv:
    return env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])


@torch.no_grad()
def collect_trajectories(model: DreamerV3, env: GymEnv, length: int, sequences: int,
                         deterministic: bool = True, max_steps: int = 100_000) -> Trajectories:
    """Run ``model``'s policy on ``env`` until ``sequences`` windows of ``length`` steps, each inside
    one episode, are recorded (consecutive, non-overlapping windows of every world).

    The model's own acting state and env are untouched; ``env`` is reset first. With
    ``deterministic`` no random numbers are drawn from torch.
    """
    length = check_int("length", length, low=2)
    sequences = check_int("sequences", sequences, low=1)
    policy = model.policy
    venv = _as_vec_env(env)
    n, device = venv.num_envs, model.device
    obs = venv.reset()
    latent = policy.world_model.rssm.initial(n, device)
    prev_action = torch.zeros(n, policy.action_dim, device=device)
    is_first = torch.ones(n, dtype=torch.bool, device=device)
    windows: list[tuple[dict[str, np.ndarray], np.ndarray]] = []
    current: list[list[tuple[dict[str, np.ndarray], np.ndarray]]] = [[] for _ in range(n)]
    steps = 0
    while len(windows) < sequences:
        if steps * n >= max_steps:
            raise RuntimeError(f"collected only {len(windows)} of {sequences} windows of {length} steps in "
                               f"{max_steps} env steps: are the env's episodes shorter than {length} steps?")
        tensors = policy.obs_as_tensors(obs)
        action, latent = policy.act(tensors, latent, prev_action, is_first, deterministic)
        obs, _, dones, _ = venv.step(policy.to_env_action(action))
        steps += 1
        seen = {k: v.cpu().numpy() for k, v in tensors.items()}
        taken = action.cpu().numpy()
        for i in range(n):
            current[i].append(({k: v[i] for k, v in seen.items()}, taken[i]))
            if len(current[i]) == length:
                windows.append((
                    {k: np.stack([step[0][k] for step in current[i]]) for k in seen},
                    np.stack([step[1] for step in current[i]]),
                ))
                current[i] = []
            if dones[i]:
                current[i] = []
        prev_action, is_first = action, torch.as_tensor(dones, device=device)
    windows = windows[:sequences]
    return Trajectories({k: np.stack([w[0][k] for w in windows]) for k in windows[0][0]},
                        np.stack([w[1] for w in windows]))


@torch.no_grad()
def open_loop_prediction(model: DreamerV3, trajectories: Trajectories, context: int,
                         horizon: int) -> OpenLoopPrediction:
    """Observe the first ``context`` steps of every trajectory, imagine the next ``horizon`` from
    the actions taken, and decode both, in observation units (vectors back from symlog, images in
    their stored range).

    Latents take the mode of the posterior and of the prior, so the result is deterministic.
    """
    context = check_int("context", context, low=1)
    horizon = check_int("horizon", horizon, low=1)
    if context + horizon > trajectories.length:
        raise ValueError(f"context + horizon = {context + horizon} steps, but the trajectories have only "
                         f"{trajectories.length}; collect longer ones")
    policy = model.policy
    missing = sorted(set(policy.obs_specs) - set(trajectories.obs))
    if missing:
        raise KeyError(f"trajectories lack observation keys {missing}")
    if trajectories.actions.shape[-1] != policy.action_dim:
        raise ValueError(f"trajectory actions have {trajectories.actions.shape[-1]} dims; the model's have "
                         f"{policy.action_dim}")
    wm, device = policy.world_model, model.device
    rssm = wm.rssm
    steps = context + horizon
    obs = {k: torch.as_tensor(trajectories.obs[k][:, :steps], device=device).to(spec.dtype)
           for k, spec in policy.obs_specs.items()}
    actions = torch.as_tensor(trajectories.actions[:, :steps], dtype=torch.float32, device=device)
    n = actions.shape[0]
    tokens = wm.encoder({k: v[:, :context] for k, v in obs.items()})
    step = rssm.sequence_model.stepper()
    state = rssm.initial(n, device)
    prev_action = torch.zeros_like(actions[:, 0])
    is_first = torch.ones(n, dtype=torch.bool, device=device)
    features = []
    for t in range(steps):
        if t < context:
            state, _ = rssm.observe_step(state, prev_action, tokens[:, t], is_first, sample=False, step=step)
            is_first = torch.zeros_like(is_first)
        else:
            deter = step(state.deter, state.stoch.flatten(-2), prev_action)
            state = Latent(deter, mode_onehot(rssm.log_probs(rssm.dynamics_predictor(deter))).to(deter.dtype))
        features.append(state.features())
        prev_action = actions[:, t]
    decoded = wm.decoder(torch.stack(features, 1))
    return OpenLoopPrediction(
        context, horizon,
        predicted={k: v.cpu().numpy() for k, v in wm.decoder.in_observation_units(decoded).items()},
        actual={k: v.cpu().numpy() for k, v in obs.items()},
    )


class OpenLoopCallback(BaseCallback):
    """Every ``every`` env steps, score the world model's open-loop prediction and log it
    (``world_model/open_loop/<key>``: mean over the horizon; ``world_model/open_loop_h<h>/<key>``
    at the first and last open-loop step).

    It scores fresh trajectories of ``eval_env`` recorded with the current policy, or, given
    ``trajectories``, always the same ones (then every point measures the model on the same data).
    Works in ``learn``, ``reward_free_adapt`` and ``adapt``: pass the broken robot to watch
    adaptation. ``log_figure`` adds :meth:`OpenLoopPrediction.plot` as a TensorBoard figure (needs
    matplotlib). ``history`` keeps ``(num_timesteps, mean_error)`` of every check.
    """

    def __init__(self, eval_env: GymEnv | None = None, every: int = 10_000, context: int = 16, horizon: int = 32,
                 sequences: int = 8, trajectories: Trajectories | None = None, log_figure: bool = False,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        if (eval_env is None) == (trajectories is None):
            raise ValueError("OpenLoopCallback needs exactly one of eval_env (fresh trajectories at every "
                             "check) and trajectories (the same ones every time)")
        self.eval_env = None if eval_env is None else _as_vec_env(eval_env)
        self.trajectories = trajectories
        self.every = check_int("every", every, low=1)
        self.context = check_int("context", context, low=1)
        self.horizon = check_int("horizon", horizon, low=1)
        self.sequences = check_int("sequences", sequences, low=1)
        if trajectories is not None and context + horizon > trajectories.length:
            raise ValueError(f"context + horizon = {context + horizon} steps, but the trajectories have only "
                             f"{trajectories.length}")
        self.log_figure = bool(log_figure)
        self.history: list[tuple[int, dict[str, float]]] = []
        self.last: OpenLoopPrediction | None = None
        self._next = 0

    def _on_training_start(self) -> None:
        self._next = self.num_timesteps + self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = self.num_timesteps + self.every
            self.evaluate()
        return True

    def evaluate(self) -> OpenLoopPrediction:
        """Score now and record the result in the model's logger."""
        trajectories = self.trajectories or collect_trajectories(self.model, self.eval_env,
                                                                 self.context + self.horizon, self.sequences)
        result = open_loop_prediction(self.model, trajectories, self.context, self.horizon)
        self.last = result
        self.history.append((self.num_timesteps, result.mean_error))
        for key, err in result.error.items():
            self.logger.record(f"world_model/open_loop/{key}", float(err.mean()))
            self.logger.record(f"world_model/open_loop_h1/{key}", float(err[0]))
            self.logger.record(f"world_model/open_loop_h{self.horizon}/{key}", float(err[-1]))
        if self.log_figure:
            from stable_baselines3.common.logger import Figure

            self.logger.record("world_model/open_loop_plot", Figure(result.plot(), close=True),
                               exclude=("stdout", "log", "json", "csv"))
        self.logger.dump(self.num_timesteps)  # like EvalCallback: the point lands at this step
        if self.verbose:
            print(f"open-loop error at {self.num_timesteps} steps: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in result.mean_error.items()))
        return result
