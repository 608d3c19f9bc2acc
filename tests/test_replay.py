"""Sequence replay: per-stream rings, episode boundaries, the online queue and latents."""

import numpy as np
import pytest
import torch

from sb3_dreamer.replay import SequenceReplay


def make_replay(capacity=20, n_envs=2, with_reward=True):
    return SequenceReplay(capacity, n_envs, {"obs": 1}, action_dim=1, latent_dims=(3, 4), device="cpu",
                          with_reward=with_reward, seed=0)


def record(values, first=None, with_reward=True):
    n = len(values)
    rec = {
        "obs": torch.tensor(values, dtype=torch.float32)[:, None],
        "action": torch.zeros(n, 1),
        "is_first": torch.tensor(first if first is not None else [False] * n),
        "is_last": torch.zeros(n, dtype=torch.bool),
        "is_terminal": torch.zeros(n, dtype=torch.bool),
    }
    if with_reward:
        rec["reward"] = torch.tensor(values, dtype=torch.float32)
    return rec


def test_sequences_are_consecutive_steps_of_one_stream():
    replay = make_replay()
    for t in range(8):
        replay.add(record([t, 100 + t]))
    batch, (env_idx, time_idx) = replay.sample(16, 4)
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
    batch, index = replay.sample(2, 3)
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
