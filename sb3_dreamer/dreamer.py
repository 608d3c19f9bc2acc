"""``DreamerV3``: the 2025 DreamerV3 recipe behind the Stable-Baselines3 ``BaseAlgorithm`` API."""

from __future__ import annotations

import copy
import dataclasses
import io
import pathlib
import time
import warnings
from collections.abc import Callable
from typing import Any, TypeVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import check_for_correct_spaces, safe_mean
from stable_baselines3.common.vec_env import VecEnv

from sb3_dreamer import files
from sb3_dreamer.adaptation import FreezePolicy, RewardFreeEnv, RewardFreeVecEnv, steps_for
from sb3_dreamer.behavior import Actor
from sb3_dreamer.policies import CnnPolicy, DreamerPolicy, MlpPolicy, MultiInputPolicy, RecurrentState
from sb3_dreamer.replay import SequenceReplay
from sb3_dreamer.update import DreamerUpdate, LossScales
from sb3_dreamer.validation import (
    check_adaptation_arguments,
    check_capacity,
    check_demonstration,
    check_device,
    check_learn_arguments,
    check_model_arguments,
    check_policy,
    check_seed,
    make_config,
)
from sb3_dreamer.world_model import Latent

SelfDreamerV3 = TypeVar("SelfDreamerV3", bound="DreamerV3")

#: ``demonstrator(observations, episode_starts) -> actions``: a controller that acts in every env
#: in the agent's place (env action space, one row per env); ``episode_starts`` flags the envs
#: whose observation starts an episode, so a stateful controller can reset them.
Demonstrator = Callable[[Any, np.ndarray], np.ndarray]

#: Marks a file written by :meth:`DreamerV3.save_replay_buffer` (bump when its layout changes).
REPLAY_FORMAT = "sb3_dreamer.replay/2"


class DreamerV3(BaseAlgorithm):
    """DreamerV3 (Hafner et al., 2025) with the SB3 API.

    :param policy: ``"MlpPolicy"`` (vector Box observations), ``"CnnPolicy"`` (image Box) or
        ``"MultiInputPolicy"`` (Dict of vectors and images).
    :param env: a Gymnasium env, an SB3 ``VecEnv`` of any size, or an env id.
    :param learning_rate: LaProp learning rate (4e-5 in the recipe).
    :param size: model size, ``"size1m"`` .. ``"size400m"`` or ``"debug"`` (see ``presets.SIZES``).
    :param train_ratio: replayed steps per environment step, DreamerV3's definition:
        updates per env step = ``train_ratio / (batch_size * batch_length)``.
    :param batch_size: sequences per update.
    :param batch_length: trained steps per sequence (one more step is replayed as context).
    :param buffer_size: replay capacity in environment steps, over all envs together.
    :param learning_starts: environment steps collected before the first update.
    :param config: overrides of :class:`~sb3_dreamer.presets.DreamerConfig` hyper-parameters.
    :param cuda_graph: capture the update in a CUDA graph (default: on when the device is CUDA).
    :param amp: bf16 autocast in the update (default: on when the device is CUDA).
    :param compile: ``torch.compile`` the per-step functions of the update's loops over time and
        its imagination losses (default: on when the device is CUDA; the first update then takes a
        few minutes).
    """

    policy_aliases = {"MlpPolicy": MlpPolicy, "CnnPolicy": CnnPolicy, "MultiInputPolicy": MultiInputPolicy}
    policy: DreamerPolicy

    #: What a run of ``learn`` changes besides the networks; adaptation puts all of it back.
    _RUN_STATE = (
        "env", "n_envs", "num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num",
        "_n_updates", "_update_credit", "_train_metrics", "ep_info_buffer", "ep_success_buffer", "_logger",
        "_custom_logger", "start_time", "_current_progress_remaining", "_last_episode_starts",
        "_last_original_obs",
    )
    #: Keyword arguments ``load`` may override: the hyper-parameters that keep the saved shapes.
    LOAD_OVERRIDES = (
        "learning_rate", "train_ratio", "batch_size", "batch_length", "buffer_size", "learning_starts",
        "cuda_graph", "amp", "compile", "tensorboard_log", "verbose", "seed", "dreamer_config",
    )

    def __init__(
        self,
        policy: str | type[DreamerPolicy],
        env: GymEnv | str | None,
        learning_rate: float = 4e-5,
        size: str = "size1m",
        train_ratio: float = 32.0,
        batch_size: int = 16,
        batch_length: int = 64,
        buffer_size: int = 1_000_000,
        learning_starts: int | None = None,
        config: dict[str, Any] | None = None,
        cuda_graph: bool | None = None,
        amp: bool | None = None,
        compile: bool | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: torch.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        check_policy(policy, self.policy_aliases)
        check_seed(seed)
        check_device(device)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
            supported_action_spaces=(spaces.Box, spaces.Discrete),
        )
        self.size = size
        self.train_ratio = train_ratio
        self.batch_size = batch_size
        self.batch_length = batch_length
        self.buffer_size = buffer_size
        self.learning_starts = batch_size * batch_length if learning_starts is None else learning_starts
        self.dreamer_config = make_config(config)
        self._update_credit = 0.0  # fractional updates owed; saved, so a resumed run keeps its cadence
        self.cuda_graph = cuda_graph
        self.amp = amp
        self.compile = compile
        if _init_setup_model:
            self._setup_model()

    # ----- setup -------------------------------------------------------------------------------

    def _setup_model(self) -> None:
        check_model_arguments(self)  # also covers the overrides and custom_objects of load
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(
            self.observation_space,
            self.action_space,
            size=self.size,
            config=self.dreamer_config,
            learning_rate=self.learning_rate,
            **self.policy_kwargs,
        ).to(self.device)
        self.replay_buffer = self._make_replay(self.n_envs)
        self._updater = self._make_updater(self.policy.optimizer, LossScales.from_config(self.policy))
        self._reset_acting_state(self.n_envs)
        self._train_metrics: dict[str, torch.Tensor] = {}

    def _make_updater(self, optimizer: torch.optim.Optimizer, scales: LossScales,
                      anchor: Actor | None = None) -> DreamerUpdate:
        """The update step on ``optimizer`` and ``scales`` (``anchor``: the actor ``scales.anchor``
        measures the KL from), with this model's CUDA-graph, autocast and compile switches."""
        return DreamerUpdate(self.policy, optimizer, scales, cuda_graph=self.cuda_graph, amp=self.amp,
                             compile=self.compile, anchor=anchor)

    def _make_replay(self, n_envs: int, with_reward: bool = True) -> SequenceReplay:
        return SequenceReplay(**self._replay_arguments(n_envs, with_reward, self.buffer_size))

    def _replay_arguments(self, n_envs: int, with_reward: bool, capacity: int) -> dict[str, Any]:
        """Constructor arguments of a replay for this model's spaces and latents."""
        size = self.policy.model_size
        check_capacity(capacity, n_envs, self.batch_length)
        return dict(
            capacity=capacity,
            n_envs=n_envs,
            observations=self.policy.obs_specs,
            action_dim=self.policy.action_dim,
            latent_dims=(size.deter, size.stoch * size.classes),
            device=self.device,
            with_reward=with_reward,
            seed=self.seed,
        )

    def _reset_acting_state(self, n_envs: int) -> None:
        self._latent = self.policy.world_model.rssm.initial(n_envs, self.device)
        self._prev_action = torch.zeros(n_envs, self.policy.action_dim, device=self.device)
        self._last_reward = np.zeros(n_envs, np.float32)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_updater", "_latent", "_prev_action", "_last_reward",
                "_train_metrics", "adaptation_replay"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Swap the env (same spaces); a different number of envs starts a new, empty replay."""
        old_n = self.n_envs
        super().set_env(env, force_reset=force_reset)
        if self.n_envs != old_n:
            if len(self.replay_buffer):
                warnings.warn(f"set_env changed the number of envs from {old_n} to {self.n_envs}: the replay "
                              f"buffer ({len(self.replay_buffer)} steps) is replaced by an empty one", stacklevel=2)
            self.replay_buffer = self._make_replay(self.n_envs)
        self._reset_acting_state(self.n_envs)

    # ----- acting ------------------------------------------------------------------------------

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: RecurrentState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, RecurrentState]:
        """Actions and the next recurrent state ``(h, z, prev_action)``; ``state=None`` starts fresh."""
        return self.policy.predict(observation, state, episode_start, deterministic)

    def _collect_step(self, env: VecEnv, replay: SequenceReplay, action_noise: float = 0.0,
                      store_reward: bool = True, demonstrator: Demonstrator | None = None,
                      ) -> tuple[np.ndarray, np.ndarray, list[dict]]:
        """Act in every env once (the actor, or ``demonstrator`` in its place), store the
        transition(s) and advance the recurrent state."""
        policy = self.policy
        obs = policy.obs_as_tensors(self._last_obs)
        is_first = torch.as_tensor(self._last_episode_starts, device=self.device)
        if demonstrator is None:
            action, self._latent = policy.act(obs, self._latent, self._prev_action, is_first)
        else:
            with torch.no_grad():
                self._latent = policy.observe(obs, self._latent, self._prev_action, is_first)
            shown = policy.from_env_action(demonstrator(self._last_obs, np.asarray(self._last_episode_starts)))
            if len(shown) != env.num_envs:
                raise ValueError(f"the demonstrator returned {len(shown)} actions for {env.num_envs} envs")
            action = torch.as_tensor(shown, device=self.device)
        if action_noise > 0.0 and not policy.discrete:
            action = (action + action_noise * torch.randn_like(action)).clamp(-1.0, 1.0)
        record = dict(obs, action=action, is_first=is_first, is_last=torch.zeros_like(is_first),
                      is_terminal=torch.zeros_like(is_first), **self._latent_record(self._latent),
                      demonstrated=torch.full_like(is_first, demonstrator is not None))
        if store_reward:
            record["reward"] = torch.as_tensor(self._last_reward, device=self.device)
        replay.add(record)

        new_obs, rewards, dones, infos = env.step(policy.to_env_action(action))
        if store_reward:
            raw = np.asarray(rewards)
            if not (np.issubdtype(raw.dtype, np.number) or raw.dtype == bool):  # numpy would make None NaN
                raise TypeError(f"the env returned rewards that are not numbers: {rewards!r}")
            rewards = raw.astype(np.float32)
            if not np.isfinite(rewards).all():
                raise ValueError(f"the env returned a non-finite reward: {rewards}")
        ended = np.flatnonzero(dones)
        if len(ended):
            self._store_terminals(replay, ended, rewards, infos, store_reward, action)
        self._prev_action = action
        self._last_reward = np.where(dones, 0.0, rewards).astype(np.float32) if store_reward else self._last_reward
        self._last_obs = new_obs
        self._last_episode_starts = dones
        return rewards, dones, infos

    def _store_terminals(self, replay: SequenceReplay, ended: np.ndarray, rewards: np.ndarray,
                         infos: list[dict], store_reward: bool, action: torch.Tensor) -> None:
        """Append the last observation of every finished episode as its own ``is_last`` record,
        with its posterior after ``action``, the last one taken.

        That latent only ever starts a sequence whose next step is an ``is_first``, which resets
        the state, so its mode is stored: no sample is drawn from the random stream that acting
        and sampling the replay use.
        """
        policy = self.policy
        finals = [infos[i]["terminal_observation"] for i in ended]
        if isinstance(finals[0], dict):
            final_obs = {k: np.stack([f[k] for f in finals]) for k in finals[0]}
        else:
            final_obs = np.stack(finals)
        record = policy.obs_as_tensors(final_obs)
        rows = torch.as_tensor(ended, device=self.device)
        n = len(ended)
        before = Latent(self._latent.deter[rows], self._latent.stoch[rows])
        latent = policy.observe(record, before, action[rows], torch.zeros(n, dtype=torch.bool, device=self.device),
                                deterministic=True)
        record.update(self._latent_record(latent))
        terminal = np.array([not infos[i].get("TimeLimit.truncated", False) for i in ended])
        record.update(
            action=torch.zeros(n, policy.action_dim, device=self.device),
            is_first=torch.zeros(n, dtype=torch.bool, device=self.device),
            is_last=torch.ones(n, dtype=torch.bool, device=self.device),
            is_terminal=torch.as_tensor(terminal, device=self.device),
        )
        if store_reward:
            record["reward"] = torch.as_tensor(rewards[ended], device=self.device)
        replay.add(record, ended)

    @staticmethod
    def _latent_record(latent: Latent) -> dict[str, torch.Tensor]:
        """The replay columns of a posterior latent: ``deter`` and the flattened one-hot ``stoch``."""
        return {"deter": latent.deter, "stoch": latent.stoch.flatten(-2)}

    # ----- training ----------------------------------------------------------------------------

    @property
    def updates_per_step(self) -> float:
        """Gradient updates per environment step implied by ``train_ratio``."""
        return self.train_ratio / (self.batch_size * self.batch_length)

    def train(self, gradient_steps: int, replay: SequenceReplay | None = None,
              updater: DreamerUpdate | None = None) -> None:
        """Run ``gradient_steps`` updates on batches from ``replay`` (the model's own by default)."""
        replay = self.replay_buffer if replay is None else replay
        updater = self._updater if updater is None else updater
        for _ in range(gradient_steps):
            batch, index = replay.sample(self.batch_size, self.batch_length + 1)
            post, metrics = updater(batch)
            replay.write_latents((index[0], index[1][:, 1:]), post.deter, post.stoch)
            self._n_updates += 1
        if gradient_steps:
            self._train_metrics = metrics

    def _run_loop(
        self,
        total_timesteps: int,
        callback: BaseCallback,
        log_interval: int | None,
        replay: SequenceReplay,
        updater: DreamerUpdate,
        train_ratio: float,
        action_noise: float = 0.0,
        store_reward: bool = True,
        learning_starts: int | None = None,
        demonstrator: Demonstrator | None = None,
    ) -> None:
        """Collect (with ``demonstrator`` acting, if given) and train in SB3's callback order until
        ``total_timesteps``.

        Training starts after ``learning_starts`` env steps (the model's own by default) and as
        soon as the replay holds one full sequence.
        """
        learning_starts = self.learning_starts if learning_starts is None else learning_starts
        callback.on_training_start(locals(), globals())
        assert self.env is not None
        updates_per_env_step = train_ratio / (self.batch_size * self.batch_length)
        episodes_at_dump = self._episode_num
        while self.num_timesteps < total_timesteps:
            callback.on_rollout_start()
            rewards, dones, infos = self._collect_step(self.env, replay, action_noise, store_reward, demonstrator)
            self.num_timesteps += self.env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                break
            self._update_info_buffer(infos, dones)
            self._episode_num += int(np.sum(dones))
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            callback.on_rollout_end()
            if self.num_timesteps >= learning_starts and replay.can_sample(self.batch_length + 1):
                self._update_credit += self.env.num_envs * updates_per_env_step
                steps = int(self._update_credit)
                self._update_credit -= steps
                self.train(steps, replay, updater)
            if log_interval is not None and self._episode_num - episodes_at_dump >= log_interval:
                episodes_at_dump = self._episode_num
                self.dump_logs()
        callback.on_training_end()

    def learn(
        self: SelfDreamerV3,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DreamerV3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDreamerV3:
        """Collect ``total_timesteps`` env steps, training at ``train_ratio`` (SB3 semantics)."""
        return self._learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def _learn(self: SelfDreamerV3, total_timesteps: int, callback: MaybeCallback, log_interval: int,
               tb_log_name: str, reset_num_timesteps: bool, progress_bar: bool, train: bool = True,
               **loop_kwargs: Any) -> SelfDreamerV3:
        """``learn``'s body (collecting only, without ``train``); ``loop_kwargs`` go to ``_run_loop``
        (e.g. a demonstrator)."""
        total_timesteps = check_learn_arguments(total_timesteps, log_interval, tb_log_name)
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if reset_num_timesteps or self._last_obs is None:
            self._reset_acting_state(self.n_envs)
        self._run_loop(total_timesteps, callback, log_interval, self.replay_buffer, self._updater,
                       self.train_ratio if train else 0.0, **loop_kwargs)
        return self

    def learn_from_demonstrations(
        self: SelfDreamerV3,
        demonstrator: Demonstrator,
        total_timesteps: int,
        action_noise: float = 0.0,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DreamerV3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDreamerV3:
        """``learn``, with ``demonstrator`` (a scripted controller, teleoperation) acting instead of
        the actor: its transitions fill the replay and everything trains on them at ``train_ratio``.

        The replay keeps them beside the agent's own data in a later ``learn``, so the world model
        and the critic know the states a competent policy reaches before the actor can reach them.
        ``action_noise`` (std, in the normalised [-1, 1] action space) widens what is shown.
        """
        if demonstrator is None:
            raise TypeError("demonstrator must be callable (observations, episode_starts) -> actions, got None")
        check_demonstration(demonstrator, action_noise)
        if not isinstance(self.action_space, spaces.Box):
            raise TypeError(f"learn_from_demonstrations needs a Box action space, got {self.action_space}")
        return self._learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar,
                           action_noise=action_noise, demonstrator=demonstrator)

    def fill_replay(
        self: SelfDreamerV3,
        total_timesteps: int,
        demonstrator: Demonstrator | None = None,
        action_noise: float = 0.0,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DreamerV3",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDreamerV3:
        """Collect ``total_timesteps`` env steps into the replay without a single update: the actor
        acts as in ``learn`` (or ``demonstrator``, as in ``learn_from_demonstrations``).

        For a model loaded without its replay: a ``learn`` that went on at once would train its
        first thousands of updates on the few sequences collected so far, which can undo what the
        model had learnt; filled first, the replay again holds data of the policy being trained.
        """
        check_demonstration(demonstrator, action_noise)
        return self._learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar,
                           train=False, action_noise=action_noise, demonstrator=demonstrator)

    # ----- adaptation --------------------------------------------------------------------------

    def reward_free_adapt(
        self: SelfDreamerV3,
        env: GymEnv,
        minutes: float = 60.0,
        *,
        steps: int | None = None,
        train_ratio: float = 2048.0,
        freeze: str | FreezePolicy = "dynamics",
        world_model_lr: float = 4e-6,
        actor_critic_lr: float | None = None,
        action_noise: float = 0.02,
        policy_anchor: float = 0.0,
        callback: MaybeCallback = None,
        progress_bar: bool = False,
        log_interval: int | None = 4,
        tb_log_name: str = "RewardFreeAdapt",
    ) -> SelfDreamerV3:
        """Keep adapting on ``env`` without ever reading its reward (the paper's method).

        ``minutes`` of interaction per world become steps through the env's ``control_dt``
        (``steps`` overrides). Rewards are withheld by :class:`RewardFreeVecEnv` (and, for a single
        Gymnasium env, :class:`RewardFreeEnv` below SB3's ``Monitor``) and the new
        transitions go to a fresh replay with no reward column. Only the parts ``freeze`` names
        train, at ``world_model_lr``, on its losses; the actor-critic retrains in imagination on
        the frozen reward head at ``train_ratio``, at ``actor_critic_lr`` (default: the model's
        ``learning_rate``); Gaussian ``action_noise`` is added to the normalised actions while
        collecting. ``policy_anchor`` (ours; 0, the paper's, leaves it out) weighs a KL from the
        actor adaptation started with, on the imagined states, so the retrained actor stays near it.
        """
        check_adaptation_arguments(minutes, steps, train_ratio, world_model_lr, actor_critic_lr, action_noise,
                                   policy_anchor, log_interval, tb_log_name)
        policy = FreezePolicy.resolve(freeze).without_reward()
        return self._adapt(env, minutes, steps, train_ratio, policy, world_model_lr, actor_critic_lr, action_noise,
                           policy_anchor, callback, progress_bar, log_interval, tb_log_name, reward_free=True)

    def adapt(
        self: SelfDreamerV3,
        env: GymEnv,
        minutes: float = 60.0,
        *,
        steps: int | None = None,
        train_ratio: float = 2048.0,
        freeze: str | FreezePolicy = "all",
        world_model_lr: float = 4e-6,
        actor_critic_lr: float | None = None,
        action_noise: float = 0.02,
        policy_anchor: float = 0.0,
        callback: MaybeCallback = None,
        progress_bar: bool = False,
        log_interval: int | None = 4,
        tb_log_name: str = "PrivilegedAdapt",
    ) -> SelfDreamerV3:
        """The privileged baseline: the same loop as :meth:`reward_free_adapt`, with rewards and
        (by default) the whole world model trainable at the reduced learning rate."""
        check_adaptation_arguments(minutes, steps, train_ratio, world_model_lr, actor_critic_lr, action_noise,
                                   policy_anchor, log_interval, tb_log_name)
        return self._adapt(env, minutes, steps, train_ratio, FreezePolicy.resolve(freeze), world_model_lr,
                           actor_critic_lr, action_noise, policy_anchor, callback, progress_bar, log_interval,
                           tb_log_name, reward_free=False)

    def _adapt(self, env, minutes, steps, train_ratio, freeze: FreezePolicy, world_model_lr, actor_critic_lr,
               action_noise, policy_anchor, callback, progress_bar, log_interval, tb_log_name, reward_free: bool):
        if reward_free and isinstance(env, gym.Env):
            env = RewardFreeEnv(env)  # below the Monitor that _wrap_env adds, which would read the reward
        venv = self._wrap_env(env, self.verbose)
        check_for_correct_spaces(venv, self.observation_space, self.action_space)
        if reward_free:
            venv = RewardFreeVecEnv(venv)
        per_world = steps_for(venv, minutes, steps)
        # Room for the whole window (each step, plus one terminal record per episode end), not the
        # pre-training buffer_size: the paper's 60 minutes are 36 K steps beside a 5 M-step buffer.
        capacity = min(self.buffer_size, max(2 * per_world, self.batch_length + 1) * venv.num_envs)
        replay = SequenceReplay(**self._replay_arguments(venv.num_envs, not reward_free, capacity))
        policy = self.policy
        world_params = freeze.apply(policy.world_model)
        behavior_params = [p for p in policy.behavior.parameters() if p.requires_grad]
        behavior_lr = self.learning_rate if actor_critic_lr is None else actor_critic_lr
        optimizer = policy.make_optimizer(behavior_params, behavior_lr)
        if world_params:
            optimizer.add_param_group({"params": world_params, "lr": world_model_lr})
        self._carry_optimizer_state(optimizer)
        scales = LossScales.from_config(policy)
        world_scales = {k: freeze.losses.get(k, 0.0) for k in scales.world_model()}
        # Adaptation replays hold no demonstrations, so there is nothing to clone.
        scales = dataclasses.replace(scales, **world_scales, repval=0.0 if reward_free else scales.repval, bc=0.0,
                                     anchor=policy_anchor)
        anchor = copy.deepcopy(policy.behavior.actor).requires_grad_(False) if policy_anchor else None
        updater = self._make_updater(optimizer, scales, anchor)
        saved = {name: self.__dict__[name] for name in self._RUN_STATE if name in self.__dict__}
        self.env, self.n_envs, self._last_obs, self._update_credit = venv, venv.num_envs, None, 0.0
        try:
            total, callback = self._setup_learn(per_world * venv.num_envs, callback, True, tb_log_name, progress_bar)
            self._reset_acting_state(venv.num_envs)
            # The model is already trained, so updates start with the first full sequence.
            self._run_loop(total, callback, log_interval, replay, updater, train_ratio, action_noise,
                           store_reward=not reward_free, learning_starts=0)
        finally:
            policy.world_model.requires_grad_(True)
            for name in self._RUN_STATE:
                self.__dict__.pop(name, None)
            self.__dict__.update(saved)
            self._last_obs = None
            self._reset_acting_state(self.n_envs)
        self.adaptation_replay = replay
        return self

    def _carry_optimizer_state(self, optimizer: torch.optim.Optimizer) -> None:
        """Start ``optimizer`` from the pre-training moments of the parameters it holds.

        A fresh LaProp would take sign-like first steps of full learning rate on every weight of a
        converged network and re-run the warm-up; continuing the moments makes adaptation pick up
        where pre-training stopped, only at the new learning rates.
        """
        pretrained = self.policy.optimizer.state
        for group in optimizer.param_groups:
            for param in group["params"]:
                if param in pretrained:
                    optimizer.state[param] = {k: v.clone() for k, v in pretrained[param].items()}

    def dump_logs(self) -> None:
        """Write rollout/*, time/* and train/* to SB3's logger."""
        elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        if self.ep_info_buffer:
            if "r" in self.ep_info_buffer[0]:
                self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
            if "progress" in self.ep_info_buffer[0]:
                self.logger.record("rollout/progress_mean",
                                   safe_mean([ep["progress"] for ep in self.ep_info_buffer]))
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, value in self._train_metrics.items():
            self.logger.record(f"train/{key}", float(value))
        self.logger.dump(step=self.num_timesteps)

    # ----- persistence ------------------------------------------------------------------------

    def save(self, path: str | pathlib.Path | io.BufferedIOBase, exclude=None, include=None) -> None:
        """SB3's save, written atomically: a kill mid-save leaves the previous file intact."""
        if not isinstance(path, (str, pathlib.Path)):
            return super().save(path, exclude, include)
        with files.atomic_write(files.zip_path(path)) as file:
            super().save(file, exclude, include)
        return None

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfDreamerV3],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: torch.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfDreamerV3:
        """SB3's load, after checking that ``path`` is a complete DreamerV3 zip.

        ``kwargs`` may override the hyper-parameters in :attr:`LOAD_OVERRIDES`; they and
        ``custom_objects`` are validated like constructor arguments.
        """
        unknown = sorted(set(kwargs) - set(cls.LOAD_OVERRIDES))
        if unknown:
            raise TypeError(f"load() got unknown overrides {unknown}; it accepts {list(cls.LOAD_OVERRIDES)}")
        files.check_model_file(path)
        check_device(device)
        check_seed(kwargs.get("seed"))
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        # The loaded optimiser state carries the saved settings; the model's (maybe overridden) ones apply.
        cfg = model.dreamer_config
        for group in model.policy.optimizer.param_groups:
            group.update(lr=model.learning_rate, beta1=cfg.beta1, beta2=cfg.beta2, eps=cfg.eps, agc=cfg.agc,
                         warmup=cfg.warmup)
        return model

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Save the filled part of the replay (all streams, with their latents) and this model's
        counters with ``torch.save``, atomically."""
        state = {"format": REPLAY_FORMAT, "counters": self._counters(), "replay": self.replay_buffer.state_dict()}
        if not isinstance(path, (str, pathlib.Path)):
            torch.save(state, path)
            return
        with files.atomic_write(path) as file:
            torch.save(state, file)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, check_counters: bool = True) -> None:
        """Load a replay saved by :meth:`save_replay_buffer` into this model's replay.

        Its env streams, capacity and fields must match this model's. With ``check_counters``, a
        model that has already trained (``num_timesteps > 0``) only takes the replay saved with
        it: one saved at other counters comes from another checkpoint and is refused.
        """
        state = files.load_torch_file(path, "replay file")
        name = f"'{path}'" if isinstance(path, (str, pathlib.Path)) else repr(path)
        if not isinstance(state, dict) or state.get("format") != REPLAY_FORMAT:
            raise ValueError(f"replay file {name} was not written by DreamerV3.save_replay_buffer")
        saved, mine = state["counters"], self._counters()
        if check_counters and self.num_timesteps > 0 and saved != mine:
            raise ValueError(f"replay file {name} was saved at {saved}, but this model is at {mine}: the two come "
                             "from different checkpoints (pass check_counters=False to load it anyway)")
        try:
            self.replay_buffer.load_state_dict(state["replay"])
        except ValueError as error:
            raise ValueError(f"replay file {name} does not fit this model: {error}") from error

    def _counters(self) -> dict[str, int]:
        """The counters that tie a replay file to the model zip saved with it."""
        return {"num_timesteps": int(self.num_timesteps), "n_updates": int(self._n_updates)}
