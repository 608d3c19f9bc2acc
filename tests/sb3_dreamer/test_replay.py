"""Sequence replay: per-stream rings, episode boundaries, the online queue and latents."""

import numpy as np
import pytest
import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.observations import ObservationSpec
from sb3_dreamer.replay import SequenceReplay
from tests.conftest import TEST_KWARGS


def make_replay(capacity=20, n_envs=2, with_reward=True):
    return SequenceReplay(capacity, n_envs, {"obs": ObservationSpec((1,), torch.float32)}, action_dim=1,
                          latent_dims=(3, 4), device="cpu", with_reward=with_reward, seed=0)


def record(values, first=None, with_reward=True):
    n = len(values)
    rec = {
        "obs": torch.tensor(values, dtype=torch.float32)[:, None],
        "action": torch.zeros(n, 1),
        "is_first": torch.tensor(first if first is not None else [False] * n),
        "is_last": torch.zeros(n, dtype=torch.bool),
        "is_terminal": torch.zeros(n, dtype=torch.bool),
        "deter": torch.ones(n, 3),
        "stoch": torch.ones(n, 4),
    }
    if with_reward:
        rec["reward"] = torch.tensor(values, dtype=torch.float32)
    return rec


def test_sequences_are_consecutive_steps_of_one_stream():
    replay = make_replay()
    for t in range(8):
        replay.add(record([t, 100 + t]))
    batch, (env_idx, _time_idx) = replay.sample(16, 4)
    obs = batch["obs"][..., 0]
    assert obs.shape == (16, 4)
    diffs = obs[:, 1:] - obs[:, :-1]
    assert torch.equal(diffs, torch.ones_like(diffs))  # never mixes streams, never skips
    stream = (obs[:, 0] >= 100).long()
    assert torch.equal(env_idx[:, 0], stream)


def test_ring_wraps_and_keeps_only_recent_steps():
    replay = make_replay(capacity=10, n_envs=2)  # 5 steps per stream
    for t in range(12):
        replay.add(record([t, 100 + t]))
    assert len(replay) == 10
    batch, _ = replay.sample(64, 3)
    obs = batch["obs"][..., 0]
    assert obs[obs < 100].min() >= 7  # steps 0..6 were overwritten
    diffs = obs[:, 1:] - obs[:, :-1]
    assert torch.equal(diffs, torch.ones_like(diffs))


def test_online_queue_serves_new_steps_first():
    replay = make_replay(capacity=200, n_envs=1)
    for t in range(4):
        replay.add(record([t]))
    first, _ = replay.sample(1, 4)
    assert first["obs"][0, :, 0].tolist() == [0, 1, 2, 3]
    for t in range(4, 7):
        replay.add(record([t]))
    second, _ = replay.sample(1, 4)
    assert second["obs"][0, :, 0].tolist() == [3, 4, 5, 6]  # overlaps by the one context step


def test_partial_adds_per_stream_for_episode_ends():
    replay = make_replay()
    replay.add(record([0, 100]))
    replay.add(record([1]), env_ids=np.array([1]))  # only stream 1 ended: an extra record
    assert replay.written.tolist() == [1, 2]


def test_latents_round_trip():
    replay = make_replay()
    for t in range(6):
        replay.add(record([t, 100 + t]))
    _batch, index = replay.sample(2, 3)
    deter = torch.randn(2, 3, 3)
    stoch = torch.randn(2, 3, 2, 2)
    replay.write_latents(index, deter, stoch)
    env_idx, time_idx = index
    torch.testing.assert_close(replay.data["deter"][env_idx, time_idx], deter)
    torch.testing.assert_close(replay.data["stoch"][env_idx, time_idx], stoch.flatten(-2))


def test_reward_free_replay_refuses_rewards():
    replay = make_replay(with_reward=False)
    assert "reward" not in replay.data
    replay.add(record([0, 1], with_reward=False))
    with pytest.raises(ValueError, match="reward-free"):
        replay.add(record([0, 1], with_reward=True))


def test_sampling_before_enough_data_is_a_clear_error():
    replay = make_replay()
    replay.add(record([0, 1]))
    with pytest.raises(RuntimeError, match="no sequence"):
        replay.sample(2, 4)


def test_state_dict_round_trip():
    replay = make_replay()
    for t in range(6):
        replay.add(record([t, 100 + t]))
    other = make_replay()
    other.load_state_dict(replay.state_dict())
    assert all(torch.equal(other.data[k], replay.data[k]) for k in replay.data)
    # The sampling state comes along: both replays now draw the same batches.
    for _ in range(3):
        assert torch.equal(replay.sample(2, 3)[1][1], other.sample(2, 3)[1][1])
    with pytest.raises(ValueError, match="2 env streams of 10 steps"):
        make_replay(capacity=40).load_state_dict(replay.state_dict())


def test_step_before_every_is_first_is_last():
    # Stream 0's first episode is abandoned after 5 steps (no is_last record), stream 1's ends
    # properly; in every sampled sequence the step before an is_first is is_last.
    replay = make_replay(capacity=40)
    for t in range(12):
        rec = record([t, 100 + t], first=[t in (0, 5), t in (0, 6)])
        rec["is_last"] = torch.tensor([False, t == 5])
        replay.add(rec)
    batch, _ = replay.sample(64, 4)
    before_first = batch["is_first"][:, 1:]
    assert before_first.any()
    assert batch["is_last"][:, :-1][before_first].all()
    assert not batch["is_terminal"].any()
    assert not replay.data["is_last"][0].any()  # marked in the batch, the record is unchanged


def test_every_acted_step_is_stored_with_its_posterior():
    # Before any update has written latents back, each record (terminal ones too) holds the
    # posterior computed while acting, so no sampled sequence starts from an all-zero latent:
    # stoch is one-hot, and deter is non-zero past an episode's first step (at init a first
    # step's deter is exactly zero, the zero-bias core's output from the zero state).
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **{**TEST_KWARGS, "learning_starts": 10_000})
    model.learn(70)  # three and a half 20-step episodes, no update
    replay, size = model.replay_buffer, model.policy.model_size
    assert model._n_updates == 0 and len(replay) == 73
    data = {k: v[0, :73] for k, v in replay.data.items()}
    stoch = data["stoch"].reshape(73, size.stoch, size.classes)
    torch.testing.assert_close(stoch, stoch.round().clamp(0, 1))  # one-hot up to straight-through rounding
    torch.testing.assert_close(stoch.sum(-1), torch.ones(73, size.stoch))
    assert torch.equal(data["deter"].abs().sum(-1) > 0, ~data["is_first"])
    for _ in range(4):
        batch, _ = replay.sample(16, 33)
        torch.testing.assert_close(batch["stoch"][:, 0].sum(-1), torch.full((16,), float(size.stoch)))


def test_a_new_learn_ends_the_abandoned_episode():
    # learn() resets the env: the episode cut at step 50 has no is_last record of its own.
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **{**TEST_KWARGS, "learning_starts": 10_000})
    model.learn(50)
    model.learn(30)
    replay = model.replay_buffer
    assert not replay.data["is_last"][0, 51] and replay.data["is_first"][0, 52]  # 50 steps + 2 episode ends
    batch, _ = replay.sample(64, 16)
    before_first = batch["is_first"][:, 1:]
    assert before_first.any() and batch["is_last"][:, :-1][before_first].all()


def test_state_dict_holds_only_the_filled_part():
    replay = make_replay(capacity=2000)
    for t in range(6):
        replay.add(record([t, 100 + t]))
    replay.add(record([7]), np.array([1]))
    state = replay.state_dict()
    assert all(v.shape[:2] == (2, 7) for v in state["data"].values())
    other = make_replay(capacity=2000)
    other.add(record([-1, -1]))
    other.load_state_dict(state)
    assert all(torch.equal(other.data[k], replay.data[k]) for k in replay.data)
