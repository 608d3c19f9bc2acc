"""Sequence replay on the training device: one ring buffer per environment stream.

Each record is one time step of one environment: its observation, the action then taken, the
reward that arrived with the observation, the ``is_first``/``is_last``/``is_terminal`` flags, whether
a demonstrator chose the action (``demonstrated``), and the latest posterior latent computed for it
(DreamerV3's replay context: a training sequence starts from the stored latent of its first step).
As in the official agent, a record arrives with the posterior computed while acting, and each
update that trains on it writes its posterior back.
Storage is torch tensors on the training device; only the small index arrays of a batch are built
on the host.

Sampling is uniform over every stored sequence, after an online queue: each newly completed
stretch of ``length - 1`` steps is trained on once as soon as it exists.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np
import torch

from sb3_dreamer.observations import ObservationSpec

FLAGS = ("is_first", "is_last", "is_terminal")


def mark_abandoned(is_first: torch.Tensor, is_last: torch.Tensor) -> torch.Tensor:
    """``is_last`` (B, T) also set on every step followed by an ``is_first`` within the sequence.

    An episode cut short by a reset (a new ``learn``, ``set_env``, adaptation) has no ``is_last``
    record; marking the step before the next start, as the official replay does, keeps the replay
    value loss's lambda-return from running across into the next episode.
    """
    next_first = torch.zeros_like(is_first)
    next_first[:, :-1] = is_first[:, 1:]
    return is_last | next_first


class SequenceReplay:
    """Replay of ``capacity`` steps in total, split evenly over ``n_envs`` streams; each
    observation key is held in its spec's shape and dtype (images as uint8)."""

    def __init__(
        self,
        capacity: int,
        n_envs: int,
        observations: Mapping[str, ObservationSpec],
        action_dim: int,
        latent_dims: tuple[int, int],
        device: torch.device | str,
        with_reward: bool = True,
        seed: int | None = None,
    ) -> None:
        if capacity < n_envs:
            raise ValueError(f"replay capacity {capacity} is smaller than the number of envs {n_envs}")
        self.n_envs = n_envs
        self.stream_length = capacity // n_envs
        self.device = torch.device(device)
        self.with_reward = with_reward
        shape = (n_envs, self.stream_length)

        def zeros(*dims: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.zeros(*shape, *dims, dtype=dtype, device=self.device)

        self.data: dict[str, torch.Tensor] = {
            k: zeros(*spec.shape, dtype=spec.dtype) for k, spec in observations.items()}
        self.data["action"] = zeros(action_dim)
        if with_reward:
            self.data["reward"] = zeros()
        for flag in (*FLAGS, "demonstrated"):
            self.data[flag] = zeros(dtype=torch.bool)
        self.data["deter"] = zeros(latent_dims[0])
        self.data["stoch"] = zeros(latent_dims[1])
        self.written = np.zeros(n_envs, dtype=np.int64)  # records ever written per stream
        self._online: deque[tuple[int, int]] = deque()
        self._online_next = np.zeros(n_envs, dtype=np.int64)
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return int(np.minimum(self.written, self.stream_length).sum())

    @property
    def capacity(self) -> int:
        return self.stream_length * self.n_envs

    @property
    def bytes_per_step(self) -> int:
        """Device memory one stored step takes, over every field."""
        return sum(v[0, 0].numel() * v.element_size() for v in self.data.values())

    def add(self, record: dict[str, torch.Tensor], env_ids: np.ndarray | None = None) -> None:
        """Append one record to each stream in ``env_ids`` (all streams when None).

        ``record`` holds every observation key, ``action``, the flags, the posterior latent of the
        step (``deter`` and the flattened one-hot ``stoch``), and ``reward`` when this replay stores
        rewards; each tensor has the rows of ``env_ids`` in order. ``demonstrated`` is optional:
        without it the actions count as the agent's own.
        """
        env_ids = np.arange(self.n_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64)
        if len(env_ids) == 0:
            return
        expected = set(self.data)
        if "demonstrated" not in record:
            record = dict(record, demonstrated=torch.zeros(len(env_ids), dtype=torch.bool))
        missing = sorted(expected - set(record))
        if missing:
            raise KeyError(f"replay record lacks {missing}")
        if not self.with_reward and "reward" in record:
            raise ValueError("this replay is reward-free and refuses a reward column")
        rows = torch.as_tensor(env_ids, device=self.device)
        cols = torch.as_tensor(self.written[env_ids] % self.stream_length, device=self.device)
        for key in expected:
            self.data[key][rows, cols] = record[key].to(self.device, self.data[key].dtype)
        self.written[env_ids] += 1

    def can_sample(self, length: int) -> bool:
        return bool((np.minimum(self.written, self.stream_length) >= length).any())

    def _enqueue_online(self, length: int) -> None:
        stride = length - 1
        while True:
            ready = self.written - self._online_next >= length
            if not ready.any():
                return
            for env in np.flatnonzero(ready):
                self._online.append((int(env), int(self._online_next[env])))
                self._online_next[env] += stride

    def sample(self, batch_size: int, length: int) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """A batch of (batch_size, length) sequences and its (env, time) index for write-back.

        The batch's ``is_last`` also marks the step before every ``is_first`` (:func:`mark_abandoned`).
        """
        if not self.can_sample(length):
            raise RuntimeError(f"replay holds no sequence of length {length} yet ({len(self)} steps)")
        self._enqueue_online(length)
        oldest = self.written - np.minimum(self.written, self.stream_length)
        envs, starts = [], []
        while self._online and len(envs) < batch_size:
            env, start = self._online.popleft()
            if start >= oldest[env]:
                envs.append(env)
                starts.append(start)
        uniform = batch_size - len(envs)
        if uniform:
            num_starts = np.maximum(np.minimum(self.written, self.stream_length) - length + 1, 0)
            flat = self._rng.integers(0, num_starts.sum(), uniform)
            env = np.searchsorted(np.cumsum(num_starts), flat, side="right")
            offset = flat - (np.cumsum(num_starts) - num_starts)[env]
            envs.extend(env.tolist())
            starts.extend((oldest[env] + offset).tolist())
        env_idx = torch.as_tensor(np.asarray(envs), device=self.device)[:, None]
        time_idx = torch.as_tensor(
            (np.asarray(starts)[:, None] + np.arange(length)[None]) % self.stream_length, device=self.device
        )
        batch = {k: v[env_idx, time_idx] for k, v in self.data.items()}
        batch["is_last"] = mark_abandoned(batch["is_first"], batch["is_last"])
        return batch, (env_idx, time_idx)

    def write_latents(self, index: tuple[torch.Tensor, torch.Tensor], deter: torch.Tensor, stoch: torch.Tensor) -> None:
        """Store freshly computed posterior latents for the records at ``index``."""
        env_idx, time_idx = index
        self.data["deter"][env_idx, time_idx] = deter.detach().to(self.data["deter"].dtype)
        self.data["stoch"][env_idx, time_idx] = stoch.detach().flatten(-2).to(self.data["stoch"].dtype)

    def state_dict(self) -> dict:
        """The filled part of every stream (up to the furthest write) and the sampling state, as
        plain tensors and numbers (``torch.load(..., weights_only=True)`` reads it back)."""
        filled = int(min(self.written.max(initial=0), self.stream_length))
        return {
            "n_envs": self.n_envs,
            "stream_length": self.stream_length,
            "data": {k: v[:, :filled].to("cpu", copy=True) for k, v in self.data.items()},
            "written": torch.tensor(self.written),
            "online": torch.as_tensor(list(self._online), dtype=torch.int64).reshape(-1, 2),
            "online_next": torch.tensor(self._online_next),
            "rng": self._rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a :meth:`state_dict` of a replay with the same streams, capacity and fields; one
        saved before replays had the ``demonstrated`` column counts every action as the agent's."""
        if (state["n_envs"], state["stream_length"]) != (self.n_envs, self.stream_length):
            raise ValueError(f"it holds {state['n_envs']} env streams of {state['stream_length']} steps; this "
                             f"replay has {self.n_envs} streams of {self.stream_length} (buffer_size "
                             f"{self.capacity}); make the model with the same number of envs and buffer_size")
        data = dict(state["data"])
        if "demonstrated" not in data:
            data["demonstrated"] = torch.zeros_like(data["is_first"])
        shapes = {k: (tuple(v.shape[2:]), v.dtype) for k, v in self.data.items()}
        given = {k: (tuple(v.shape[2:]), v.dtype) for k, v in data.items()}
        if shapes != given:
            raise ValueError(f"its fields {given} differ from this replay's {shapes}")
        for k, v in data.items():
            self.data[k].zero_()
            self.data[k][:, : v.shape[1]] = v.to(self.device)
        self.written = state["written"].numpy().astype(np.int64)
        self._online = deque((int(env), int(start)) for env, start in state["online"].tolist())
        self._online_next = state["online_next"].numpy().astype(np.int64)
        self._rng.bit_generator.state = state["rng"]
