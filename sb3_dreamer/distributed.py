"""Data-parallel DreamerV3 over the ranks of ``torch.distributed``: NCCL on GPUs, gloo on CPUs.

Launch the usual PyTorch way, one process per GPU: ``torchrun --nproc_per_node=N script.py``.
:func:`init_distributed` joins the process group that torchrun describes; a
:class:`DataParallelDreamerV3` (or a model passed through :func:`make_data_parallel`) then runs
one synchronous update over all ranks:

- each rank steps its own env worlds into its own replay shard and samples
  ``batch_size / world_size`` of the global ``batch_size`` sequences from it;
- gradients are averaged with one all-reduce of a flat buffer between backward and the LaProp
  step, so every rank applies the same update to the same (broadcast) initial parameters;
- the return normaliser takes its percentiles over the imagined returns of all ranks;
- logged train metrics are averaged, finished episodes are gathered, and only rank 0 logs and
  saves; the saved file is an ordinary DreamerV3 checkpoint for one device.

The hyper-parameters keep their single-device meaning. ``num_timesteps``, ``learning_starts`` and
``total_timesteps`` count the env steps of all ranks together, ``buffer_size`` is the capacity of
all shards together, ``batch_size`` is the global batch, and ``train_ratio`` is replayed steps per
global env step: updates per global env step = ``train_ratio / (batch_size * batch_length)``.
With N ranks of E worlds, each loop iteration is N * E global env steps and therefore
N * E * train_ratio / (batch_size * batch_length) synchronous updates, each replaying
``batch_size * batch_length`` steps split evenly over the ranks.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from stable_baselines3.common.logger import Logger

from sb3_dreamer.behavior import Actor, ReturnNormalizer
from sb3_dreamer.dreamer import DreamerV3
from sb3_dreamer.policies import DreamerPolicy
from sb3_dreamer.replay import SequenceReplay
from sb3_dreamer.update import DreamerUpdate, LossScales

#: torchrun's description of one process; all are needed to join a group.
TORCHRUN_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


@dataclass(frozen=True)
class DistributedContext:
    """Where this process sits: its rank among ``world_size`` and the device it trains on."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        """Rank 0: the one process that logs and saves."""
        return self.rank == 0


def init_distributed(device: str | torch.device = "auto", timeout: timedelta | None = None) -> DistributedContext:
    """Join the process group torchrun describes (NCCL on CUDA, gloo on CPU).

    Under torchrun each rank trains on ``cuda:LOCAL_RANK`` (``device`` ``"auto"`` with CUDA
    present, or ``"cuda"``) or on the CPU (``"cpu"``). Without torchrun's variables this is a
    plain single process of world size 1 on ``device``, so one script serves both launches.
    NVLink multicast is always switched off (``NCCL_NVLS_ENABLE=0``): on a shared host it can put
    GPUs out of service. ``timeout`` bounds each collective (PyTorch's default when None), so a rank
    that died does not leave the others waiting for long.
    """
    os.environ["NCCL_NVLS_ENABLE"] = "0"
    if str(device) == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(device)
    except RuntimeError as error:
        raise ValueError(f"unknown device {device!r}: use 'auto', 'cpu', 'cuda' or 'cuda:N'") from error
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"data-parallel training runs on 'cpu' or 'cuda', not {device}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device {device} was asked for but torch sees no CUDA device")
    present = [name for name in TORCHRUN_VARS if name in os.environ]
    if not present:
        return DistributedContext(0, 1, 0, device)
    missing = [name for name in TORCHRUN_VARS if name not in os.environ]
    if missing:
        raise RuntimeError(f"incomplete torchrun environment: {missing} unset while {present} are set")
    if device.index is not None:
        raise ValueError(f"under torchrun each rank trains on cuda:LOCAL_RANK; pass 'cuda' or 'auto', not {device}")
    rank, world_size, local_rank = (int(os.environ[name]) for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK"))
    use_cuda = device.type == "cuda"
    if use_cuda:
        if local_rank >= torch.cuda.device_count():
            raise RuntimeError(f"LOCAL_RANK {local_rank} has no GPU: this host has {torch.cuda.device_count()}")
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo", rank=rank, world_size=world_size,
                                timeout=timeout, device_id=device if use_cuda else None)
    return DistributedContext(rank, world_size, local_rank, device)


def _world() -> tuple[int, int]:
    """(rank, world size) of the default process group; (0, 1) when none is initialised."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _host_group() -> dist.ProcessGroup | None:
    """A gloo group for the small host-side agreements, so that they never touch a GPU stream."""
    if dist.get_backend() == "gloo":
        return None
    return dist.new_group(backend="gloo")


class GatheredReturnNormalizer(ReturnNormalizer):
    """A :class:`ReturnNormalizer` whose percentiles cover the returns of every rank.

    The returns of all ranks are gathered into one tensor of static size first, so every rank
    updates the same statistics from the same values, exactly as one device holding the whole
    batch would, with no host sync.
    """

    def __init__(self, base: ReturnNormalizer, world_size: int) -> None:
        super().__init__(base.rate, base.limit, 0.0, 0.0)
        self.quantile_levels = base.quantile_levels
        self.world_size = world_size
        self.load_state_dict(base.state_dict())
        self.to(base.low.device)

    @torch.no_grad()
    def update(self, returns: torch.Tensor) -> None:
        local = returns.detach().float().flatten()
        gathered = local.new_empty(self.world_size * local.numel())
        dist.all_gather_single(gathered, local)
        super().update(gathered)


class DataParallelUpdate(DreamerUpdate):
    """:class:`DreamerUpdate` with gradients and metrics averaged over all ranks.

    The averaging is one all-reduce of a flat gradient buffer (and one of the stacked metrics),
    issued on the device's stream, so the step stays free of host syncs and is still captured
    in one CUDA graph on GPUs.
    """

    def __init__(self, policy: DreamerPolicy, optimizer: torch.optim.Optimizer, scales: LossScales, world_size: int,
                 cuda_graph: bool | None = None, amp: bool | None = None, compile: bool | None = None,
                 anchor: Actor | None = None) -> None:
        super().__init__(policy, optimizer, scales, cuda_graph=cuda_graph, amp=amp, compile=compile, anchor=anchor)
        self.world_size = world_size

    def _reduce_gradients(self) -> None:
        grads = [p.grad for group in self.optimizer.param_groups for p in group["params"] if p.grad is not None]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat.div_(self.world_size)
        torch._foreach_copy_(grads, [part.view_as(g) for part, g in zip(flat.split([g.numel() for g in grads]), grads)])

    def _reduce_metrics(self, metrics: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        values = torch.stack([value.detach().float() for value in metrics.values()])
        dist.all_reduce(values)
        values.div_(self.world_size)
        return dict(zip(metrics, values.unbind()))


class ShardedReplay(SequenceReplay):
    """One rank's shard of the global replay: it samples its ``1 / world_size`` of a global batch.

    Whether sampling may begin is agreed by all ranks (all can, or none does), so that every rank
    enters the same synchronous updates; once agreed it stays true, as streams only grow.
    """

    def __init__(self, *args: Any, world_size: int, group: dist.ProcessGroup | None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.world_size = world_size
        self.group = group
        self._agreed_length = 0

    def can_sample(self, length: int) -> bool:
        if length <= self._agreed_length:
            return True
        ready = torch.tensor([int(super().can_sample(length))])
        dist.all_reduce(ready, op=dist.ReduceOp.MIN, group=self.group)
        if ready.item():
            self._agreed_length = length
        return bool(ready.item())

    def sample(self, batch_size: int, length: int) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """This shard's ``batch_size / world_size`` sequences of a global batch of ``batch_size``."""
        if batch_size % self.world_size:
            raise ValueError(f"global batch_size {batch_size} does not split over {self.world_size} ranks")
        return super().sample(batch_size // self.world_size, length)


class DataParallelDreamerV3(DreamerV3):
    """:class:`DreamerV3` trained data-parallel over the ranks of the default process group.

    Same arguments as :class:`DreamerV3`, with the global meaning the module docstring gives:
    ``batch_size`` must divide by the world size and every rank must step the same number of
    worlds. Rank ``r`` seeds itself (torch, replay sampling and its env) with ``seed + r``;
    the parameters are broadcast from rank 0. :meth:`save` writes on rank 0 only and is a no-op
    elsewhere, so checkpoint callbacks can run on every rank. Without a process group (world size
    1) it is a plain DreamerV3, adaptation included; across ranks, adaptation is refused: it runs
    on one device, from the checkpoint loaded with ``DreamerV3.load``.
    """

    def _setup_model(self) -> None:
        self._join_world()
        super()._setup_model()
        self._make_parallel()

    def _join_world(self) -> None:
        """Read rank and world size, offset the seed by the rank, open the host-side group."""
        self._rank, self._world = _world()
        if self.batch_size % self._world:
            raise ValueError(f"batch_size {self.batch_size} (the global batch) must be a multiple of the "
                             f"world size {self._world}")
        if self.seed is not None:
            self.seed += self._rank
        self._host = _host_group() if self._world > 1 else None

    def _make_updater(self, optimizer: torch.optim.Optimizer, scales: LossScales,
                      anchor: Actor | None = None) -> DreamerUpdate:
        """Across ranks, the update that averages gradients; alone, the plain one."""
        if self._world == 1:
            return super()._make_updater(optimizer, scales, anchor)
        return DataParallelUpdate(self.policy, optimizer, scales, self._world, cuda_graph=self.cuda_graph,
                                  amp=self.amp, compile=self.compile, anchor=anchor)

    def _make_parallel(self) -> None:
        """Swap in the gathering normaliser, broadcast rank 0's state (the update is
        :meth:`_make_updater`'s)."""
        if self._world == 1:
            return
        counts = torch.tensor([self.n_envs])
        gathered = [torch.zeros_like(counts) for _ in range(self._world)]
        dist.all_gather(gathered, counts, group=self._host)
        if any(int(c) != self.n_envs for c in gathered):
            raise ValueError(f"every rank must step the same number of worlds; got {[int(c) for c in gathered]}")
        behavior = self.policy.behavior
        behavior.retnorm = GatheredReturnNormalizer(behavior.retnorm, self._world)
        with torch.no_grad():
            for tensor in self.policy.state_dict().values():
                dist.broadcast(tensor, src=0)
        if self._rank != 0:
            self.set_logger(Logger(folder=None, output_formats=[]))

    @property
    def rank(self) -> int:
        return self._rank

    @property
    def world_size(self) -> int:
        return self._world

    def _make_replay(self, n_envs: int, with_reward: bool = True) -> SequenceReplay:
        if self._world == 1:
            return super()._make_replay(n_envs, with_reward)
        return ShardedReplay(**self._replay_arguments(n_envs, with_reward, self.buffer_size // self._world),
                             world_size=self._world, group=self._host)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_rank", "_world", "_host"]

    def _setup_learn(self, total_timesteps, callback=None, reset_num_timesteps=True, tb_log_name="run",
                     progress_bar=False):
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name,
                                    progress_bar and self._rank == 0)

    def _run_loop(self, total_timesteps, callback, log_interval, replay, updater, train_ratio, *args, **kwargs):
        """The loop credits updates per step of this rank's worlds; each is ``world_size`` global steps."""
        super()._run_loop(total_timesteps, callback, log_interval, replay, updater, train_ratio * self._world,
                          *args, **kwargs)

    def _collect_step(self, env, replay, action_noise=0.0, store_reward=True, demonstrator=None):
        """One step of this rank's worlds; ``num_timesteps`` also counts the other ranks' steps."""
        out = super()._collect_step(env, replay, action_noise, store_reward, demonstrator)
        self.num_timesteps += (self._world - 1) * env.num_envs
        return out

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        """Record the finished episodes of every rank, so all ranks log the same rollout statistics."""
        if self._world == 1:
            return super()._update_info_buffer(infos, dones)
        dones = np.zeros(len(infos), bool) if dones is None else np.asarray(dones, bool)
        mine = [({k: info[k] for k in ("episode", "is_success") if k in info}, bool(done))
                for info, done in zip(infos, dones) if done or "episode" in info]
        counts = torch.tensor([len(mine), int(dones.sum())])
        dist.all_reduce(counts, group=self._host)
        # The loop adds this rank's finished episodes to _episode_num; add the other ranks' here.
        self._episode_num += int(counts[1]) - int(dones.sum())
        if not int(counts[0]):
            return None
        gathered: list[list] = [None] * self._world  # type: ignore[list-item]
        dist.all_gather_object(gathered, mine, group=self._host)
        merged = [entry for rank_entries in gathered for entry in rank_entries]
        return super()._update_info_buffer([info for info, _ in merged], np.array([done for _, done in merged]))

    def save(self, path, exclude=None, include=None) -> None:
        """Save on rank 0 (an ordinary single-device checkpoint); other ranks write nothing."""
        if self._rank == 0:
            super().save(path, exclude, include)

    def _adapt(self, *args: Any, **kwargs: Any):
        if self._world > 1:
            raise NotImplementedError("adaptation runs on one device: save on rank 0, then DreamerV3.load the "
                                      "checkpoint in a single process")
        return super()._adapt(*args, **kwargs)


def make_data_parallel(model: DreamerV3) -> DataParallelDreamerV3:
    """Make an existing ``model`` that has not collected data yet data-parallel, in place; return it.

    Like ``torch.nn.utils.parametrize``, this changes the object's class to the subclass that
    adds the behaviour (:class:`DataParallelDreamerV3`): the policy, env and counters are kept,
    the replay is replaced by this rank's empty shard and the update by the averaging one, the
    seed is offset by the rank and every rank takes rank 0's parameters. Call it on every rank,
    before the first ``learn``.
    """
    if isinstance(model, DataParallelDreamerV3):
        raise TypeError("the model is already data-parallel")
    if len(model.replay_buffer):
        raise ValueError(f"the model's replay already holds {len(model.replay_buffer)} steps; make it "
                         "data-parallel before collecting, so that each rank owns its shard from the start")
    model.__class__ = DataParallelDreamerV3
    model._join_world()
    model.set_random_seed(model.seed)
    model.replay_buffer = model._make_replay(model.n_envs)
    model._updater = model._make_updater(model.policy.optimizer, LossScales.from_config(model.policy))
    model._make_parallel()
    return model
