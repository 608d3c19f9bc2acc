"""Reward-free adaptation and the privileged baseline (``sb3_dreamer.adaptation`` through
``DreamerV3.reward_free_adapt`` / ``adapt``): what trains, that no reward leaks in, minutes through
the env's ``control_dt``, and the loop continuing a trained model. The progress tracking the
paper's protocol is scored with: ``test_evaluation.py``."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import FreezePolicy, UpdateCounter
from sb3_dreamer.evaluation import (
    ProgressCallback,
)
from sb3_dreamer.world_model import WorldModel
from tests.conftest import TEST_KWARGS

#: Few enough steps for a quick test, enough for a dozen updates at one update per step.
ADAPT = {"steps": 48, "train_ratio": 256.0, "world_model_lr": 1e-4}


@pytest.fixture(scope="module")
def pretrained_path(tmp_path_factory, trained_model) -> pathlib.Path:
    path = tmp_path_factory.mktemp("adaptation") / "pretrained.zip"
    trained_model.save(path)
    return path


def _load(path: pathlib.Path, env, **kwargs) -> DreamerV3:
    """A fresh copy of the pre-trained agent that updates after 33 steps (one sequence)."""
    return DreamerV3.load(path, env=env, learning_starts=33, **kwargs)


class GrabOptimizer(BaseCallback):
    """Keeps the adaptation's optimiser and which parameters required grad while it ran."""

    def _on_step(self) -> bool:
        self.optimizer = self.locals["updater"].optimizer
        self.requires_grad = {n: p.requires_grad for n, p in self.model.policy.named_parameters()}
        return True


class GrabMetrics(BaseCallback):
    """The names of the metrics the adaptation's updates reported."""

    def __init__(self) -> None:
        super().__init__()
        self.names: set[str] = set()

    def _on_step(self) -> bool:
        self.names |= set(self.model._train_metrics)
        return True


def _world_model_params(model: DreamerV3, parts) -> dict[str, torch.Tensor]:
    wm = model.policy.world_model
    return {f"{part}.{n}": p.detach().clone() for part in parts for n, p in wm.get_submodule(part).named_parameters()}


CASES = {
    "reward-free dynamics": ("reward_free_adapt", "dynamics"),
    "reward-free anchored": ("reward_free_adapt", "anchored"),
    "reward-free dynamics+continue": ("reward_free_adapt", "dynamics+continue"),
    "reward-free all": ("reward_free_adapt", "all"),
    "reward-free custom": ("reward_free_adapt", FreezePolicy(("rssm.sequence_model",), {"dyn": 1.0})),
    "privileged all": ("adapt", "all"),
    "reward-free none": ("reward_free_adapt", "none"),
    "privileged none": ("adapt", "none"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_frozen_parameters_stay_bit_identical_and_trainable_ones_change(pretrained_path, case):
    method, freeze = CASES[case]
    policy = FreezePolicy.resolve(freeze)
    if method == "reward_free_adapt":
        policy = policy.without_reward()
    frozen_parts = [p for p in WorldModel.PARTS if p not in policy.trainable]
    model = _load(pretrained_path, PointReach())
    frozen_before = _world_model_params(model, frozen_parts)
    trained_before = _world_model_params(model, policy.trainable)
    actor_before = [p.detach().clone() for p in model.policy.actor.parameters()]
    grab, updates = GrabOptimizer(), UpdateCounter()
    getattr(model, method)(PointReach(), freeze=freeze, callback=[grab, updates], **ADAPT)

    assert updates.updates >= 10  # 48 - 33 steps after the first full sequence, one update per step
    for name, value in _world_model_params(model, frozen_parts).items():
        assert torch.equal(value, frozen_before[name]), f"frozen {name} changed"
    for part in policy.trainable:
        after = _world_model_params(model, [part])
        assert any(not torch.equal(v, trained_before[n]) for n, v in after.items()), f"trainable {part} did not change"
    assert any(not torch.equal(a, b) for a, b in zip(model.policy.actor.parameters(), actor_before))

    wm = model.policy.world_model
    trainable = {id(p) for part in policy.trainable for p in wm.get_submodule(part).parameters()}
    trainable |= {id(p) for p in model.policy.behavior.parameters() if p.requires_grad}
    held = [p for group in grab.optimizer.param_groups for p in group["params"]]
    assert len(held) == len(trainable) and {id(p) for p in held} == trainable
    lrs = sorted(group["lr"] for group in grab.optimizer.param_groups)
    assert lrs == sorted([model.learning_rate] + [ADAPT["world_model_lr"]] * bool(policy.trainable))
    wm_names = {f"world_model.{part}." for part in frozen_parts}
    assert not any(grad for n, grad in grab.requires_grad.items() if any(n.startswith(w) for w in wm_names))
    assert all(p.requires_grad for p in model.policy.world_model.parameters()), "requires_grad not restored"


@pytest.mark.parametrize("method", ["reward_free_adapt", "adapt"])
def test_actor_critic_lr_sets_the_behaviour_rate_and_leaves_the_model_rate(pretrained_path, method):
    model = _load(pretrained_path, PointReach())
    grab = GrabOptimizer()
    getattr(model, method)(PointReach(), freeze="dynamics", callback=grab, actor_critic_lr=1e-6, **ADAPT)
    behavior = {id(p) for p in model.policy.behavior.parameters()}
    rates = {group["lr"] for group in grab.optimizer.param_groups
             if {id(p) for p in group["params"]} <= behavior}
    assert rates == {1e-6}
    assert model.learning_rate != 1e-6  # the override is for this adaptation only


def _visited_features(model: DreamerV3, env, steps: int) -> torch.Tensor:
    """Posterior features of the states ``model``'s policy visits on ``env``, one per step."""
    obs, state, feats = env.reset(seed=0)[0], None, []
    for _ in range(steps):
        action, state = model.predict(obs[None], state, deterministic=True)
        feats.append(torch.cat([torch.as_tensor(state[1]), torch.as_tensor(state[0])], -1))
        obs, _, terminated, truncated, _ = env.step(action[0])
        if terminated or truncated:
            obs, state = env.reset()[0], None
    return torch.cat(feats)


def test_policy_anchor_keeps_the_actor_near_the_one_adaptation_started_from(pretrained_path):
    """With a strong anchor the retrained actor's actions move far less from the pre-trained ones
    than without; the anchor's KL is reported and no anchor leaves the update as it was."""
    feats = None
    moved = {}
    for weight in (0.0, 100.0):
        model = _load(pretrained_path, PointReach())
        actor = model.policy.actor
        if feats is None:
            feats = _visited_features(model, PointReach(), 100)
        before = actor.sample(feats, deterministic=True).detach()
        grab = GrabMetrics()
        model.reward_free_adapt(PointReach(), freeze="anchored", policy_anchor=weight, callback=grab,
                                **{**ADAPT, "steps": 200})
        moved[weight] = float((actor.sample(feats, deterministic=True) - before).abs().mean())
        assert ("loss_anchor" in grab.names) == bool(weight)
    assert moved[100.0] < 0.1 * moved[0.0], moved  # measured: 0.001 against 0.72


def test_actor_kl_is_zero_to_itself_and_matches_the_gaussian_formula(pretrained_path):
    import copy

    model = _load(pretrained_path, PointReach())
    actor = model.policy.actor
    feats = torch.randn(64, model.policy.world_model.feat_dim)
    torch.testing.assert_close(actor.kl_to(copy.deepcopy(actor), feats), torch.zeros(64), atol=1e-6, rtol=0)
    other = copy.deepcopy(actor)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(0.1 * torch.randn_like(p))
    (m, s), (m0, s0) = actor._params(feats), other._params(feats)
    expected = torch.distributions.kl_divergence(torch.distributions.Normal(m, s), torch.distributions.Normal(m0, s0))
    torch.testing.assert_close(actor.kl_to(other, feats), expected.sum(-1), rtol=1e-5, atol=1e-6)


def test_policy_anchor_sends_no_gradient_to_the_reference_actor(pretrained_path):
    """The anchor's KL pulls the adapting actor only: even a reference that requires grad gets none."""
    import copy

    policy = _load(pretrained_path, PointReach()).policy
    actor = policy.actor
    reference = copy.deepcopy(actor).requires_grad_(True)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    feats = torch.randn(64, policy.world_model.feat_dim)
    actor.kl_to(reference, feats).sum().backward()
    assert all(p.grad is None for p in reference.parameters())
    assert all(p.grad is not None and p.grad.any() for p in actor.out.parameters())


class Poison:
    """A reward that raises on any use: reading it in any way fails the test."""

    def _fail(self, *args, **kwargs):
        raise AssertionError("a withheld reward was read")

    __array__ = __getitem__ = __iter__ = __len__ = __float__ = __bool__ = __eq__ = _fail
    __add__ = __radd__ = __mul__ = __rmul__ = __sub__ = __rsub__ = __neg__ = _fail
    __hash__ = None


class PoisonedRewards(VecEnvWrapper):
    """Rewards (and episode returns) that are NaN or raise if read."""

    def __init__(self, venv, raising: bool) -> None:
        super().__init__(venv)
        self.raising = raising

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            infos[i]["episode"] = {"r": Poison() if self.raising else np.nan, "l": 20, "t": 0.0}
        return obs, Poison() if self.raising else np.full(self.num_envs, np.nan, np.float32), dones, infos


@pytest.mark.parametrize("raising", [True, False], ids=["raising", "nan"])
def test_poisoned_rewards_adapt_without_error_or_nan(pretrained_path, raising):
    env = PoisonedRewards(DummyVecEnv([PointReach, PointReach]), raising)
    model = _load(pretrained_path, env)
    updates = UpdateCounter()
    model.reward_free_adapt(env, callback=updates, **ADAPT)
    assert updates.updates >= 10
    for name, param in model.policy.named_parameters():
        assert torch.isfinite(param).all(), name
    assert "reward" not in model.adaptation_replay.data
    assert len(model.adaptation_replay) > 0
    # The poison is real: the privileged loop, which reads rewards, trips on it.
    with pytest.raises((AssertionError, ValueError)):
        _load(pretrained_path, env).adapt(env, **ADAPT)


class PoisonedPointReach(PointReach):
    """A plain Gymnasium env whose reward raises on any use."""

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        return obs, Poison(), terminated, truncated, info


def test_a_plain_gymnasium_env_adapts_reward_free_without_its_reward_being_read(pretrained_path):
    """SB3's Monitor, which wraps a single env, does float(reward); reward-free adaptation must keep
    it from ever seeing one, and still count episodes."""
    model = _load(pretrained_path, PointReach())
    updates, progress = UpdateCounter(), ProgressCallback(control_dt=0.1)
    model.reward_free_adapt(PoisonedPointReach(), callback=[updates, progress], **ADAPT)
    assert updates.updates >= 10 and "reward" not in model.adaptation_replay.data
    assert [e.steps for e in progress.tracker.episodes] == [20, 40]
    with pytest.raises(AssertionError, match="a withheld reward was read"):
        _load(pretrained_path, PointReach()).adapt(PoisonedPointReach(), **ADAPT)


def test_adaptation_replay_holds_the_window_not_the_pretraining_buffer(pretrained_path):
    model = _load(pretrained_path, PointReach(), buffer_size=100_000)
    model.reward_free_adapt(DummyVecEnv([PointReach, PointReach]), **ADAPT)
    replay = model.adaptation_replay
    assert replay.n_envs == 2 and replay.stream_length == 2 * ADAPT["steps"]  # steps + terminal records
    assert len(replay) >= 2 * ADAPT["steps"]


def test_minutes_become_steps_through_control_dt(pretrained_path):
    model = _load(pretrained_path, PointReach())
    progress = ProgressCallback()
    model.reward_free_adapt(PointReach(), minutes=0.1, train_ratio=64.0, callback=progress)
    assert progress.num_timesteps == 60  # 6 s of interaction at 10 Hz
    assert [e.steps for e in progress.tracker.episodes] == [20, 40, 60]
    np.testing.assert_allclose([e.minutes for e in progress.tracker.episodes], [2 / 60, 4 / 60, 6 / 60])
    with pytest.raises(ValueError, match="control_dt"):
        model.reward_free_adapt(PointReach(control_dt=None), minutes=1.0)


class _GrabUpdater(BaseCallback):
    def _on_step(self) -> bool:
        self.updater = self.locals["updater"]
        return True


def test_adaptation_trains_from_the_first_sequence_and_keeps_the_moments():
    """The adaptation loop continues a trained model: no prefill wait, optimiser moments carried over."""
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(150)
    pretrained_steps = {p: model.policy.optimizer.state[p]["step"].item() for p in model.policy.actor.parameters()}
    model.learning_starts = 10**9  # a pre-training prefill must not delay adaptation
    grab, updates = _GrabUpdater(), UpdateCounter()
    before = model._n_updates
    model.adapt(PointReach(gain=-0.3), steps=80, train_ratio=64.0, callback=[grab, updates])
    # 80 - 32 steps after the first full sequence at ratio 64 / (8 x 32): about 12 updates
    assert updates.updates >= 10 and model._n_updates == before
    state = grab.updater.optimizer.state
    for param, steps in pretrained_steps.items():
        assert state[param]["step"].item() > steps  # continued from pre-training, not restarted
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())
