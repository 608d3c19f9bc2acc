"""``DreamerV3.learn_from_demonstrations``: a controller acts in the agent's place, its transitions
fill the replay in the agent's normalised action space, and training runs on them as it would on
the agent's own."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from tests.conftest import TEST_KWARGS

ACTION_LIMIT = 2.0
"""The env's action bound; the agent's actions are normalised to [-1, 1]."""


class Reacher:
    """A proportional controller to the target, in the env's [-2, 2] actions; records what it saw and did."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def __call__(self, obs: np.ndarray, episode_starts: np.ndarray) -> np.ndarray:
        actions = np.clip(2.0 * (obs[:, 1:2] - obs[:, 0:1]), -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32)
        self.calls.append((obs.copy(), episode_starts.copy(), actions))
        return actions


def make_env(n_envs: int = 2) -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.wrappers.RescaleAction(PointReach(), -ACTION_LIMIT, ACTION_LIMIT)] * n_envs)


def test_demonstrations_fill_the_replay_with_the_controllers_actions_and_train():
    env = make_env()
    model = DreamerV3("MlpPolicy", env, seed=0, **TEST_KWARGS)
    reacher = Reacher()
    model.learn_from_demonstrations(reacher, 200)

    assert model.num_timesteps == 200 and len(reacher.calls) == 100
    assert model._n_updates > 0
    assert reacher.calls[0][1].all() and not reacher.calls[1][1].any()  # episode starts reach the controller
    replay = model.replay_buffer
    for stream in range(env.num_envs):
        written = int(replay.written[stream])
        steps = ~replay.data["is_last"][stream, :written].cpu().numpy()
        stored = replay.data["action"][stream, :written][steps].cpu().numpy()
        shown = np.stack([actions[stream] for _, _, actions in reacher.calls])
        np.testing.assert_allclose(stored, shown / ACTION_LIMIT, atol=1e-6)  # normalised, in order

    updates = model._n_updates
    model.learn(100, reset_num_timesteps=False)  # the actor takes over on the same replay
    assert model.num_timesteps == 300 and model._n_updates > updates and len(reacher.calls) == 100


def test_fill_replay_collects_the_actors_or_a_controllers_steps_without_an_update():
    """``fill_replay``: the replay and the step count grow, the weights and the update count do not."""
    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    weights = [p.detach().clone() for p in model.policy.parameters()]
    model.fill_replay(100, demonstrator=Reacher())
    model.fill_replay(60, reset_num_timesteps=False)
    assert model.num_timesteps == 160 and model._n_updates == 0 and len(model.replay_buffer) >= 160
    assert all(torch.equal(w, p) for w, p in zip(weights, model.policy.parameters()))
    replay = model.replay_buffer
    for stream in range(2):
        written = int(replay.written[stream])
        steps = ~replay.data["is_last"][stream, :written].cpu().numpy()
        shown = replay.data["demonstrated"][stream, :written].cpu().numpy()[steps]
        assert shown[:50].all() and not shown[50:].any()  # the controller's steps, then the actor's
    model.learn(40, reset_num_timesteps=False)  # the next learn trains on what was collected
    assert model.num_timesteps == 200 and model._n_updates > 0


def test_action_noise_widens_the_demonstrations():
    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    reacher = Reacher()
    model.learn_from_demonstrations(reacher, 40, action_noise=0.1)
    stored = model.replay_buffer.data["action"][0, :20].cpu().numpy()
    shown = np.stack([actions[0] for _, _, actions in reacher.calls])
    error = stored - shown / ACTION_LIMIT
    assert 0.05 < error.std() < 0.2 and np.abs(stored).max() <= 1.0


@pytest.mark.parametrize("demonstrator, error, match", [
    (lambda obs, starts: np.zeros((1, 1), np.float32), ValueError, "returned 1 actions for 2 envs"),
    (lambda obs, starts: np.full((2, 1), 3.0, np.float32), ValueError, "out of"),
    (lambda obs, starts: np.full((2, 1), np.nan, np.float32), ValueError, "NaN"),
    ("not a controller", TypeError, "must be callable"),
])
def test_bad_demonstrators_are_refused(demonstrator, error, match):
    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    with pytest.raises(error, match=match):
        model.learn_from_demonstrations(demonstrator, 10)


def test_negative_action_noise_is_refused():
    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    with pytest.raises(ValueError, match="action_noise"):
        model.learn_from_demonstrations(Reacher(), 10, action_noise=-0.1)


def _actor_error_on_demonstrations(model: DreamerV3) -> float:
    """Mean squared gap between the actor's mean action and the demonstrator's, on replayed
    demonstration steps, from the posterior states the world model infers for them."""
    from sb3_dreamer.update import LossScales, dreamer_loss

    batch, _ = model.replay_buffer.sample(16, 16)
    with torch.no_grad():
        _, post, _ = dreamer_loss(model.policy, batch, LossScales())
        mean, _ = model.policy.behavior.actor._params(post.features())
    shown = batch["demonstrated"][:, 1:]
    return float(((mean - batch["action"][:, 1:]).square().sum(-1)[shown]).mean())


def test_behaviour_cloning_pulls_the_actor_to_the_demonstrated_actions():
    # Over two seeds: without cloning the actor's gap to the demonstrations varies by seed (measured
    # 0.012 and 0.290), with it it stays small (0.011 and 0.023).
    errors = {0.0: [], 1.0: []}
    for seed in (0, 1):
        for scale in errors:
            config = {**TEST_KWARGS["config"], "scale_bc": scale}
            model = DreamerV3("MlpPolicy", make_env(), seed=seed, **{**TEST_KWARGS, "config": config})
            model.learn_from_demonstrations(Reacher(), 600)
            torch.manual_seed(0)
            errors[scale].append(_actor_error_on_demonstrations(model))
            assert ("loss_bc" in model._train_metrics) == bool(scale)
    assert sum(errors[1.0]) < 0.5 * sum(errors[0.0]), errors


def test_cloning_loss_reads_only_the_demonstrated_steps():
    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    behavior = model.policy.behavior
    feats = torch.randn(2, 5, model.policy.world_model.feat_dim)
    actions = torch.rand(2, 5, 1) * 2 - 1
    shown = torch.zeros(2, 5, dtype=torch.bool)
    assert behavior.cloning_loss(feats, actions, shown) == 0.0
    shown[0, 1:3] = True
    loss = behavior.cloning_loss(feats, actions, shown)
    other = actions.clone()
    other[~shown] = -other[~shown]
    torch.testing.assert_close(behavior.cloning_loss(feats, other, shown), loss)
    logp, _ = behavior.actor.log_prob_entropy(feats[0, 1:3], actions[0, 1:3])
    torch.testing.assert_close(loss, -logp.mean())


def test_behaviour_cloning_sends_no_gradient_into_the_world_model():
    """Cloning trains the actor on the posterior features, detached: with every other loss off,
    the cloning loss moves the actor and leaves every world-model gradient at zero."""
    from sb3_dreamer.update import LossScales, dreamer_loss

    model = DreamerV3("MlpPolicy", make_env(), seed=0, **TEST_KWARGS)
    model.learn_from_demonstrations(Reacher(), 100)
    batch, _ = model.replay_buffer.sample(4, 16)
    assert batch["demonstrated"][:, 1:].any()
    only_cloning = LossScales(rec=0.0, rew=0.0, con=0.0, dyn=0.0, rep=0.0, policy=0.0, value=0.0, repval=0.0,
                              bc=1.0)
    policy = model.policy
    policy.zero_grad(set_to_none=True)
    loss, _, metrics = dreamer_loss(policy, batch, only_cloning)
    loss.backward()
    assert metrics["loss_bc"] > 0
    for name, param in policy.world_model.named_parameters():
        assert param.grad is None or not param.grad.any(), f"cloning reached world_model.{name}"
    assert any(p.grad is not None and p.grad.any() for p in policy.behavior.actor.parameters())
