"""The DreamerV3 policy: world model, actor, critic, slow critic and the one optimiser.

Everything that trains or is saved lives in this module, so ``save``/``load`` and
``get_parameters``/``set_parameters`` round-trip the whole agent bit-exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from sb3_dreamer.behavior import Behavior
from sb3_dreamer.observations import BOX_KEY, image_to_tensor, observation_specs
from sb3_dreamer.optim import LaProp
from sb3_dreamer.presets import SIZES, DreamerConfig
from sb3_dreamer.world_model import Latent, WorldModel

RecurrentState = tuple[np.ndarray, np.ndarray, np.ndarray]


def action_dim(space: spaces.Space) -> int:
    if isinstance(space, spaces.Discrete):
        return int(space.n)
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        if not np.all(np.isfinite(space.low)) or not np.all(np.isfinite(space.high)):
            raise ValueError("DreamerV3 needs a Box action space with finite bounds")
        return int(space.shape[0])
    raise TypeError(f"DreamerV3 supports Box (1-D) or Discrete action spaces, not {space}")


class DreamerPolicy(BasePolicy):
    """World model + behaviour + LaProp; ``predict`` is recurrent like sb3-contrib's RecurrentPPO.

    Each observation key goes to the vector MLP or the image CNN by its space
    (:mod:`sb3_dreamer.observations`); ``box_is_image`` says what a plain Box must be for this
    policy class (True: an image, False: a vector, None: either).
    """

    box_is_image: bool | None = None

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any = None,
        size: str = "size1m",
        config: DreamerConfig | None = None,
        learning_rate: float = 4e-5,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=False, normalize_images=False)
        if size not in SIZES:
            raise ValueError(f"unknown model size {size!r}; choose one of {sorted(SIZES)}")
        self.size_name = size
        self.model_size = SIZES[size]
        self.config = config or DreamerConfig()
        self.obs_specs = observation_specs(observation_space)
        self._check_box(observation_space)
        self.action_dim = action_dim(action_space)
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.world_model = WorldModel(self.obs_specs, self.action_dim, self.model_size, self.config)
        self.behavior = Behavior(self.world_model.feat_dim, action_space, self.model_size, self.config)
        self.learning_rate = learning_rate
        self.optimizer = self.make_optimizer(self.parameters(), learning_rate)

    def _check_box(self, space: spaces.Space) -> None:
        """A Box of the kind this policy class takes, or an error naming the policy to use."""
        name = type(self).__name__
        if self.box_is_image and not isinstance(space, spaces.Box):
            raise TypeError(f"{name} takes a Box image; use MultiInputPolicy for {type(space).__name__} spaces")
        if self.box_is_image is None or not isinstance(space, spaces.Box):
            return
        image = self.obs_specs[BOX_KEY].image
        if image != self.box_is_image:
            wanted, other = ("an image", "MlpPolicy") if self.box_is_image else ("a vector", "CnnPolicy")
            raise ValueError(f"{name} takes {wanted} Box, but the observation space is {space}; use {other}")

    @property
    def actor(self):
        return self.behavior.actor

    @property
    def critic(self):
        return self.behavior.critic

    @property
    def slow_critic(self):
        return self.behavior.slow_critic

    def make_optimizer(self, params, lr: float) -> LaProp:
        """LaProp over the trainable tensors among ``params``."""
        cfg = self.config
        trainable = [p for p in params if p.requires_grad]
        return LaProp(trainable, lr=lr, beta1=cfg.beta1, beta2=cfg.beta2, eps=cfg.eps, agc=cfg.agc, warmup=cfg.warmup)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(size=self.size_name, config=self.config, learning_rate=self.learning_rate)
        return data

    # ----- acting -----------------------------------------------------------------------------

    def initial_state(self, n: int) -> RecurrentState:
        size = self.model_size
        return (
            np.zeros((n, size.deter), np.float32),
            np.zeros((n, size.stoch * size.classes), np.float32),
            np.zeros((n, self.action_dim), np.float32),
        )

    def obs_as_tensors(self, observation: np.ndarray | dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Numpy observations -> tensors per key as the replay holds them: vectors flat float32,
        images (n, C, H, W) in either layout; NaN/inf, out-of-range pixels or wrong shapes are errors."""
        if isinstance(observation, dict) != isinstance(self.observation_space, spaces.Dict):
            given = f"a dict with keys {sorted(observation)}" if isinstance(observation, dict) else "an array"
            wanted = "a dict" if isinstance(self.observation_space, spaces.Dict) else "an array"
            raise TypeError(f"this model observes {self.observation_space}, so an observation is {wanted}; "
                            f"got {given}")
        obs = observation if isinstance(observation, dict) else {BOX_KEY: observation}
        missing = sorted(set(self.obs_specs) - set(obs))
        if missing:
            raise KeyError(f"observation lacks keys {missing}")
        out = {}
        for key, spec in self.obs_specs.items():
            if spec.image:
                out[key] = image_to_tensor(key, obs[key], spec, self.device)
                continue
            value = np.asarray(obs[key], dtype=np.float32)
            shape = self._obs_shape(key)
            if value.shape != shape and value.shape[1:] != shape:
                raise ValueError(f"observation {key!r} has shape {value.shape}; expected {shape} or (n_envs, *{shape})")
            value = value.reshape(-1, *spec.shape)
            if not np.isfinite(value).all():
                raise ValueError(f"observation {key!r} contains NaN or inf")
            out[key] = torch.as_tensor(value, device=self.device)
        return out

    def _obs_shape(self, key: str) -> tuple[int, ...]:
        space = self.observation_space
        return tuple(space[key].shape if isinstance(space, spaces.Dict) else space.shape)

    def _is_single(self, observation: np.ndarray | dict[str, np.ndarray]) -> bool:
        """Whether ``observation`` is one unbatched observation rather than one per env."""
        if isinstance(self.observation_space, spaces.Dict):
            return all(np.ndim(observation[k]) == len(s.shape) for k, s in self.observation_space.spaces.items())
        return np.ndim(observation) == len(self.observation_space.shape)

    @torch.no_grad()
    def observe(
        self,
        obs: dict[str, torch.Tensor],
        state: Latent,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        deterministic: bool = False,
    ) -> Latent:
        """One posterior update per env: the latent that :meth:`act` acts on and the replay stores."""
        wm = self.world_model
        state, _ = wm.rssm.observe_step(state, prev_action, wm.encoder(obs), is_first, sample=not deterministic)
        return state

    @torch.no_grad()
    def act(
        self,
        obs: dict[str, torch.Tensor],
        state: Latent,
        prev_action: torch.Tensor,
        is_first: torch.Tensor,
        deterministic: bool = False,
    ) -> tuple[torch.Tensor, Latent]:
        """One posterior update and one action (normalised: [-1, 1] Box or one-hot) per env."""
        state = self.observe(obs, state, prev_action, is_first, deterministic)
        action = self.actor.sample(state.features(), deterministic=deterministic)
        if not self.discrete:
            action = action.clamp(-1.0, 1.0)
        return action, state

    def to_env_action(self, action: torch.Tensor) -> np.ndarray:
        """Normalised agent actions -> env actions (index for Discrete, rescaled for Box)."""
        action = action.cpu().numpy()
        if not np.isfinite(action).all():
            raise FloatingPointError("the actor produced NaN or inf actions; training has diverged")
        if self.discrete:
            return action.argmax(-1) + int(self.action_space.start)
        low, high = self.action_space.low, self.action_space.high
        return (low + 0.5 * (action + 1.0) * (high - low)).astype(self.action_space.dtype)

    def from_env_action(self, action: np.ndarray) -> np.ndarray:
        """Env actions -> normalised agent actions; out-of-range or non-finite values are errors."""
        action = np.asarray(action)
        if self.discrete:
            start = int(self.action_space.start)
            index = action.reshape(-1).astype(np.int64) - start
            if (index < 0).any() or (index >= self.action_dim).any():
                raise ValueError(f"discrete action out of range [{start}, {start + self.action_dim}): {index + start}")
            return np.eye(self.action_dim, dtype=np.float32)[index]
        action = action.reshape(-1, self.action_dim).astype(np.float32)
        if not np.isfinite(action).all():
            raise ValueError("action contains NaN or inf")
        low, high = self.action_space.low, self.action_space.high
        if (action < low).any() or (action > high).any():
            raise ValueError(f"action out of the action space [{low}, {high}]: {action}")
        return (2.0 * (action - low) / (high - low) - 1.0).astype(np.float32)

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: RecurrentState | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, RecurrentState]:
        """SB3 recurrent predict: ``state`` is ``(h, z, prev_action)``; None starts fresh."""
        self.set_training_mode(False)
        obs = self.obs_as_tensors(observation)
        n = next(iter(obs.values())).shape[0]
        fresh = state is None
        if fresh:
            state = self.initial_state(n)
        if not isinstance(state, (tuple, list)) or len(state) != 3:
            raise TypeError("state must be the (h, z, prev_action) that predict returned, or None")
        h, z, prev = (np.asarray(x, np.float32) for x in state)
        size = self.model_size
        expected = ((n, size.deter), (n, size.stoch * size.classes), (n, self.action_dim))
        if (h.shape, z.shape, prev.shape) != expected:
            raise ValueError(f"recurrent state (h, z, prev_action) has shapes {h.shape}, {z.shape}, {prev.shape}; "
                             f"this model with {n} observation(s) needs {expected[0]}, {expected[1]}, {expected[2]}")
        if not (np.isfinite(h).all() and np.isfinite(z).all() and np.isfinite(prev).all()):
            raise ValueError("the recurrent state passed to predict contains NaN or inf")
        if episode_start is None:
            episode_start = np.full(n, fresh)
        episode_start = np.asarray(episode_start, bool)
        if episode_start.size != n:
            raise ValueError(f"episode_start has {episode_start.size} entries for {n} observation(s)")
        is_first = torch.as_tensor(episode_start.reshape(n) | fresh, device=self.device)
        h, z, prev = (torch.as_tensor(x, device=self.device) for x in (h, z, prev))
        latent = Latent(h, z.reshape(n, self.model_size.stoch, self.model_size.classes))
        action, latent = self.act(obs, latent, prev, is_first, deterministic)
        env_action = self.to_env_action(action)
        if self._is_single(observation):
            env_action = env_action[0]
        new_state = (latent.deter.cpu().numpy(), latent.stoch.flatten(-2).cpu().numpy(), action.cpu().numpy())
        return env_action, new_state

    def _predict(self, observation, deterministic: bool = False):
        raise NotImplementedError("DreamerPolicy is recurrent: call predict(obs, state, episode_start)")


class MlpPolicy(DreamerPolicy):
    """DreamerV3 for vector Box observations."""

    box_is_image = False


class CnnPolicy(DreamerPolicy):
    """DreamerV3 for image Box observations (uint8 in [0, 255] or float in [0, 1])."""

    box_is_image = True


class MultiInputPolicy(DreamerPolicy):
    """DreamerV3 for Dict observations: vector entries through the MLP, images through the CNN."""
