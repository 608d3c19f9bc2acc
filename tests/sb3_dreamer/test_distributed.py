"""Data-parallel DreamerV3 on CPU: two gloo ranks, spawned once for the whole module.

The ranks train in lockstep and must end bit-identical; their first update, on the two halves of
one global batch, must match a single process's update on the whole batch. To compare the
stochastic update exactly, every ``rand_like``/``randn_like`` draws the noise of the whole
global batch from one seeded generator and keeps this rank's rows (common random numbers).
"""

from __future__ import annotations

import os
import socket
from datetime import timedelta

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.overrides import TorchFunctionMode

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.distributed import (
    DataParallelDreamerV3,
    ShardedReplay,
    init_distributed,
    make_data_parallel,
)
from tests.conftest import TEST_KWARGS

WORLD = 2
GLOBAL_BATCH = TEST_KWARGS["batch_size"]
LENGTH = TEST_KWARGS["batch_length"] + 1
LEARN_STEPS = 200  # global env steps: 100 per rank, about 30 synchronous updates


class SharedNoise(TorchFunctionMode):
    """Common random numbers over ranks: call ``i`` of ``rand(_like)``/``randn(_like)`` draws a
    (world * n, ...) tensor from seed ``i`` and returns rows ``rank * n .. (rank + 1) * n`` (the
    update draws all its noise with the batch's rows first), so one process with the union batch
    sees the same noise per sequence as the ranks do."""

    def __init__(self, rank: int, world: int) -> None:
        super().__init__()
        self.rank, self.world, self.calls = rank, world, 0

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in (torch.rand_like, torch.randn_like):
            like = args[0]
            shape, dtype, device = like.shape, like.dtype, like.device
        elif func in (torch.rand, torch.randn) and "generator" not in kwargs:
            shape = torch.Size(args[0] if len(args) == 1 and not isinstance(args[0], int) else args)
            dtype, device = kwargs.get("dtype") or torch.get_default_dtype(), kwargs.get("device")
        else:
            return func(*args, **kwargs)
        self.calls += 1
        generator = torch.Generator().manual_seed(self.calls)
        draw = torch.rand if func in (torch.rand_like, torch.rand) else torch.randn
        n = shape[0]
        full = draw((self.world * n, *shape[1:]), generator=generator, dtype=dtype)
        return full[self.rank * n:(self.rank + 1) * n].to(device)


def global_batch(model: DreamerV3) -> dict[str, torch.Tensor]:
    """A fixed (GLOBAL_BATCH, LENGTH) batch in the replay's layout, the same in every process."""
    g = torch.Generator().manual_seed(123)
    size = model.policy.model_size
    shape = (GLOBAL_BATCH, LENGTH)
    stoch = torch.nn.functional.one_hot(torch.randint(size.classes, (*shape, size.stoch), generator=g), size.classes)
    return {
        "observation": torch.rand(*shape, 2, generator=g) * 2 - 1,
        "action": torch.rand(*shape, 1, generator=g) * 2 - 1,
        "reward": -torch.rand(*shape, generator=g),
        "is_first": torch.rand(*shape, generator=g) < 0.05,
        "is_last": torch.zeros(shape, dtype=torch.bool),
        "is_terminal": torch.zeros(shape, dtype=torch.bool),
        "deter": torch.randn(*shape, size.deter, generator=g) * 0.1,
        "stoch": stoch.flatten(-2).float(),
    }


def first_update(model: DreamerV3, rank: int, world: int) -> dict:
    """One update on this rank's rows of :func:`global_batch`: gradients, parameters, metrics.

    The zero-initialised output layers (reward, critic) get the same small random weights first,
    so that imagined returns and advantages are not all zero and every loss term has a gradient.
    """
    rows = GLOBAL_BATCH // world
    batch = {k: v[rank * rows:(rank + 1) * rows] for k, v in global_batch(model).items()}
    initial = {k: v.clone() for k, v in model.policy.state_dict().items()}
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for param in model.policy.parameters():
            if not param.any():
                param.copy_(0.05 * torch.randn(param.shape, generator=g))
    with SharedNoise(rank, world):
        _, metrics = model._updater(batch)
    return {
        "initial": initial,
        "grads": {n: p.grad.clone() for n, p in model.policy.named_parameters() if p.grad is not None},
        "state": {k: v.clone() for k, v in model.policy.state_dict().items()},
        "metrics": {k: float(v) for k, v in metrics.items()},
    }


def sampling_agreement(model: DreamerV3, rank: int) -> list[bool]:
    """``can_sample`` of a fresh shard as rank 0 holds a full sequence one step before rank 1."""
    replay = model._make_replay(1)
    size = model.policy.model_size
    record = {"observation": torch.zeros(1, 2), "action": torch.zeros(1, 1), "reward": torch.zeros(1),
              "deter": torch.zeros(1, size.deter), "stoch": torch.zeros(1, size.stoch * size.classes),
              **{flag: torch.zeros(1, dtype=torch.bool) for flag in ("is_first", "is_last", "is_terminal")}}
    answers = []
    for step in range(LENGTH + 1):
        if rank == 0 or step > 0:
            replay.add(record)
        answers.append(replay.can_sample(LENGTH))
    return answers


def _rank_main(rank: int, port: int, out_dir: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(WORLD), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    context = init_distributed("cpu", timeout=timedelta(seconds=120))
    try:
        # (b) the first update; each rank starts from its own random init, rank 0's is broadcast.
        model = make_data_parallel(DreamerV3("MlpPolicy", PointReach(), seed=10 * rank, **TEST_KWARGS))
        result = {"nvls": os.environ.get("NCCL_NVLS_ENABLE"), "context": context,
                  "first": first_update(model, rank, WORLD)}
        result["sampling_agreed"] = sampling_agreement(model, rank)
        # (c) the data-parallel update keeps the model's switches (compiling is lazy: no cost here).
        switches = DataParallelDreamerV3("MlpPolicy", PointReach(), seed=0, compile=True, **TEST_KWARGS)
        result["switches"] = (type(switches._updater).__name__, switches._updater.compile)
        # (a) a short learn through the data-parallel loop.
        trained = DataParallelDreamerV3("MlpPolicy", PointReach(), seed=0, verbose=1, **TEST_KWARGS)
        result["replay_is_shard"] = isinstance(trained.replay_buffer, ShardedReplay)
        result["learn_initial"] = {k: v.clone() for k, v in trained.policy.state_dict().items()}
        trained.learn(LEARN_STEPS)
        batch, _ = trained.replay_buffer.sample(trained.batch_size, LENGTH)
        result.update(
            sampled_rows=batch["action"].shape[0],
            state={k: v.clone() for k, v in trained.policy.state_dict().items()},
            num_timesteps=trained.num_timesteps,
            n_updates=trained._n_updates,
            episodes=trained._episode_num,
            ep_info=len(trained.ep_info_buffer),
            replay_steps=len(trained.replay_buffer),
            first_obs=trained.replay_buffer.data["observation"][:, :LENGTH].clone(),
            log_formats=len(trained.logger.output_formats),
        )
        try:
            trained.reward_free_adapt(PointReach(), steps=1)
        except NotImplementedError as error:
            result["adapt_refused"] = "one device" in str(error)
        trained.save(os.path.join(out_dir, f"model_rank{rank}.zip"))
        dist.barrier()
        resumed = DataParallelDreamerV3.load(os.path.join(out_dir, "model_rank0.zip"), env=PointReach(), device="cpu")
        result["resumed"] = (resumed.seed, isinstance(resumed.replay_buffer, ShardedReplay),
                             all(torch.equal(v, result["state"][k]) for k, v in resumed.policy.state_dict().items()))
        torch.save(result, os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ranks(tmp_path_factory) -> tuple[list[dict], str]:
    """Results of both ranks (spawned once) and the folder they saved into."""
    out_dir = str(tmp_path_factory.mktemp("distributed"))
    mp.spawn(_rank_main, args=(_free_port(), out_dir), nprocs=WORLD, join=True)
    return [torch.load(os.path.join(out_dir, f"rank{r}.pt"), weights_only=False) for r in range(WORLD)], out_dir


@pytest.fixture(scope="module")
def single_process_update() -> dict:
    """The reference: one plain process updating on the whole global batch."""
    return first_update(DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS), rank=0, world=1)


def test_context_and_nvls(ranks):
    results, _ = ranks
    assert [r["context"].rank for r in results] == [0, 1]
    assert all(r["context"].world_size == WORLD and r["context"].device == torch.device("cpu") for r in results)
    assert all(r["nvls"] == "0" for r in results)


def test_initial_parameters_are_rank_zeros(ranks, single_process_update):
    results, _ = ranks
    for result in results:
        for key, value in single_process_update["initial"].items():
            assert torch.equal(result["first"]["initial"][key], value), key


def test_first_update_matches_single_process(ranks, single_process_update):
    results, _ = ranks
    reference = single_process_update
    for result in results:
        first = result["first"]
        assert first["grads"].keys() == reference["grads"].keys()
        for name, grad in reference["grads"].items():
            torch.testing.assert_close(first["grads"][name], grad, rtol=1e-4, atol=1e-6 * grad.abs().max().item(),
                                       msg=lambda m, name=name: f"gradient of {name}: {m}")
        # LaProp's first step moves every element by +-lr * warm-up ramp (4e-6 here): a gradient
        # of the wrong sign would leave a gap four times the tolerance. (The return statistics,
        # large numbers, have their own test below.)
        for key, value in reference["state"].items():
            if "retnorm" not in key:
                torch.testing.assert_close(first["state"][key], value, rtol=0.0, atol=1e-6,
                                           msg=lambda m, key=key: f"{key}: {m}")
        assert first["metrics"].keys() == reference["metrics"].keys()
        for key, value in reference["metrics"].items():
            assert first["metrics"][key] == pytest.approx(value, rel=1e-4, abs=1e-6), key


def test_return_percentiles_cover_all_ranks(ranks, single_process_update):
    """The normaliser's statistics equal those of the whole batch, not of one rank's half."""
    results, _ = ranks
    for key in ("behavior.retnorm.low", "behavior.retnorm.high"):
        reference = single_process_update["state"][key]
        assert reference != 0.0
        for result in results:
            torch.testing.assert_close(result["first"]["state"][key], reference, rtol=1e-5, atol=1e-7)


def test_ranks_stay_identical_while_learning(ranks):
    results, _ = ranks
    first, second = (r["state"] for r in results)
    initial = results[0]["learn_initial"]
    assert all(torch.equal(initial[k], results[1]["learn_initial"][k]) for k in initial)
    assert sum(not torch.equal(first[k], initial[k]) for k in first) > len(first) // 2
    for key in first:
        assert torch.equal(first[key], second[key]), key
    assert results[0]["n_updates"] == results[1]["n_updates"] > 10


def test_sampling_starts_on_all_ranks_at_once(ranks):
    """A rank whose stream is full waits for the others, so no rank enters an update alone."""
    results, _ = ranks
    expected = [False] * LENGTH + [True]
    assert [r["sampling_agreed"] for r in results] == [expected, expected]


def test_the_data_parallel_update_keeps_the_models_switches(ranks):
    for result in ranks[0]:
        assert result["switches"] == ("DataParallelUpdate", True)


def test_each_rank_steps_its_own_worlds_and_only_rank_zero_logs(ranks):
    results, _ = ranks
    assert not torch.equal(results[0]["first_obs"], results[1]["first_obs"])
    assert results[0]["log_formats"] >= 1 and results[1]["log_formats"] == 0


def test_counters_are_global(ranks):
    """num_timesteps and episodes count all ranks; each rank samples its share of the batch."""
    results, _ = ranks
    for result in results:
        assert result["replay_is_shard"]
        assert result["num_timesteps"] == LEARN_STEPS
        assert result["replay_steps"] >= LEARN_STEPS // WORLD
        assert result["sampled_rows"] == GLOBAL_BATCH // WORLD
        episodes = LEARN_STEPS // PointReach().episode_length
        assert result["episodes"] == episodes
        assert result["ep_info"] == episodes
    # Updates per global env step keep the single-device train ratio. Training begins once every
    # rank's stream holds one sequence of LENGTH steps, after WORLD * LENGTH global env steps.
    assert TEST_KWARGS["learning_starts"] <= WORLD * LENGTH
    per_step = TEST_KWARGS["train_ratio"] / (GLOBAL_BATCH * (LENGTH - 1))
    assert abs(results[0]["n_updates"] - (LEARN_STEPS - WORLD * LENGTH) * per_step) <= 1


def test_rank_zero_saves_a_single_device_checkpoint(ranks):
    results, out_dir = ranks
    assert all(r.get("adapt_refused") for r in results)
    assert os.path.exists(os.path.join(out_dir, "model_rank0.zip"))
    assert not os.path.exists(os.path.join(out_dir, "model_rank1.zip"))
    loaded = DreamerV3.load(os.path.join(out_dir, "model_rank0.zip"), device="cpu")
    assert type(loaded) is DreamerV3 and loaded.batch_size == GLOBAL_BATCH
    for key, value in loaded.policy.state_dict().items():
        assert torch.equal(value, results[0]["state"][key]), key
    action, _ = loaded.predict(np.zeros(2, np.float32))
    assert action.shape == (1,)
    # Every rank can resume from it: same parameters, its own shard and seed.
    assert [r["resumed"] for r in results] == [(0, True, True), (1, True, True)]


def test_single_process_is_plain(monkeypatch):
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    context = init_distributed("cpu", timeout=timedelta(seconds=120))
    assert (context.rank, context.world_size, context.is_main) == (0, 1, True)
    model = DataParallelDreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    assert type(model.replay_buffer) is not ShardedReplay and model.world_size == 1
    model.reward_free_adapt(PointReach(), steps=2)
    assert type(model.adaptation_replay) is not ShardedReplay


def test_bad_setups_are_named(monkeypatch):
    monkeypatch.setenv("RANK", "0")
    for name in ("WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(RuntimeError, match="incomplete torchrun environment"):
        init_distributed("cpu")
    with pytest.raises(ValueError, match="unknown device"):
        init_distributed("gpu")
    with pytest.raises(ValueError, match="runs on 'cpu' or 'cuda'"):
        init_distributed("meta")
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(40)
    with pytest.raises(ValueError, match="replay already holds"):
        make_data_parallel(model)
