"""Reward-free adaptation and the privileged baseline: what trains, that no reward leaks in, that
it works on a broken robot, and the progress tracking the paper's protocol is scored with."""

from __future__ import annotations

import importlib
import pathlib

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

from examples.tasks import PointReach as TimedPointReach
from examples.tasks import ScaledReward, make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import FreezePolicy, UpdateCounter
from sb3_dreamer.evaluation import (
    ProgressCallback,
    ProgressTracker,
    evaluate_progress,
    track_progress,
)
from sb3_dreamer.world_model import WorldModel
from tests.toy_envs import PointReach

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
CHECKPOINT = EXAMPLES / "checkpoints" / "PointReach.zip"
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
    model = _load(pretrained_path, TimedPointReach())
    progress = ProgressCallback()
    model.reward_free_adapt(TimedPointReach(), minutes=0.1, train_ratio=64.0, callback=progress)
    assert progress.num_timesteps == 60  # 6 s of interaction at 10 Hz
    assert [e.steps for e in progress.tracker.episodes] == [20, 40, 60]
    np.testing.assert_allclose([e.minutes for e in progress.tracker.episodes], [2 / 60, 4 / 60, 6 / 60])
    with pytest.raises(ValueError, match="control_dt"):
        model.reward_free_adapt(PointReach(), minutes=1.0)


def test_tracker_scores_mean_progress_or_return():
    tracker = ProgressTracker(n_envs=2, control_dt=0.5)
    for step, (progress, done) in enumerate([((0.2, 1.0), (False, False)), ((0.4, 1.0), (True, False))], 1):
        infos = [{"progress": p} for p in progress]
        tracker.update(infos, np.zeros(2), np.array(done), step)
    assert tracker.metric == "progress"
    assert tracker.episodes[0].score == pytest.approx(0.3) and tracker.episodes[0].minutes == pytest.approx(1 / 60)
    # The env's own episode statistic wins over the accumulated one.
    tracker.update([{"progress": 0.0}, {"progress": 1.0, "episode": {"progress": 0.75}}], np.zeros(2),
                   np.array([False, True]), 3)
    assert tracker.scores()[-1] == 0.75

    returns = ProgressTracker(n_envs=1, control_dt=None)
    for step, reward in enumerate([1.0, 2.0, 3.0], 1):
        returns.update([{}], np.array([reward]), np.array([step == 3]), step)
    assert returns.metric == "return" and returns.scores().tolist() == [6.0] and np.isnan(returns.episodes[0].minutes)
    with pytest.raises(ValueError, match="progress"):
        returns.update([{}], np.array([np.nan]), np.array([True]), 4)


class StandStill:
    """A fixed policy that never moves the point: an episode's progress is exactly exp(-|target|)."""

    def __init__(self) -> None:
        self.targets: list[float] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.targets += [float(o[1]) for o, start in zip(obs, episode_start) if start]
        return np.zeros((len(obs), 1), np.float32), state


def test_evaluate_and_track_a_fixed_policy():
    policy = StandStill()
    scores = evaluate_progress(policy, TimedPointReach(), n_episodes=3)
    np.testing.assert_allclose(scores, np.exp(-np.abs(policy.targets[:3])), rtol=1e-6)

    policy = StandStill()
    tracker = track_progress(policy, DummyVecEnv([TimedPointReach] * 2), minutes=0.1)
    assert [e.steps for e in tracker.episodes] == [20, 20, 40, 40, 60, 60]
    assert tracker.episodes[-1].minutes == pytest.approx(0.1)
    # Targets are seen world by world at each episode start; the last two starts follow the last episodes.
    np.testing.assert_allclose(tracker.scores(), np.exp(-np.abs(policy.targets[:6])), rtol=1e-6)


@pytest.mark.parametrize("script", ["quickstart", "pretrain", "adapt", "reproduce_paper", "diagnose_world_model"])
def test_examples_have_help(script, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    with pytest.raises(SystemExit) as exit_:
        importlib.import_module(script).main(["--help"])
    assert exit_.value.code == 0
    assert "--preset" in capsys.readouterr().out


def test_shipped_checkpoint_reaches_and_fails_when_broken():
    """The examples start from this agent: good on the nominal robot, failing when its motor is
    reversed. Measured: 0.803 +- 0.110 and 0.149 +- 0.049 over 30 episodes (standard errors 0.020
    and 0.009), so the bounds sit 5 or more standard errors away."""
    scores = {}
    for broken in (False, True):
        env = make_env("PointReach", broken=broken, seed=1000, randomize=False)
        scores[broken] = evaluate_progress(DreamerV3.load(CHECKPOINT, env=env), env, 30).mean()
    assert scores[False] > 0.7 and scores[True] < 0.3, scores


def test_scaled_reward_multiplies_what_the_agent_sees_and_keeps_the_task_return():
    base = DummyVecEnv([TimedPointReach, TimedPointReach])
    scaled = ScaledReward(DummyVecEnv([TimedPointReach, TimedPointReach]), 750.0)
    base.seed(3), scaled.seed(3)
    base.reset(), scaled.reset()
    actions = np.zeros((2, 1), np.float32)
    for _ in range(3):
        _, reward, _, _ = base.step(actions)
        _, scaled_reward, _, _ = scaled.step(actions)
        np.testing.assert_allclose(scaled_reward, 750.0 * reward, rtol=1e-6)
    assert scaled.get_attr("control_dt")[0] == TimedPointReach.control_dt
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="reward scale"):
            ScaledReward(base, bad)


def test_reproduce_paper_keeps_finished_parts_and_scores_recovery(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    reproduce = importlib.import_module("reproduce_paper")
    calls = []

    def make() -> dict:
        calls.append(1)
        return {"minutes": [1.0], "progress": [0.5], "final": [0.5, 0.7]}

    part = tmp_path / "parts" / "Task_agent_seed0.json"
    first = reproduce.cached(part, make)
    assert reproduce.cached(part, make) == first and len(calls) == 1, "a finished part must not run again"

    final = {"zero-shot": {0: 0.2, 1: 0.4, 2: 0.3, 3: 0.5}, "privileged": {0: 0.6, 1: 0.8, 3: 0.52},
             "reward-free": {0: 0.4, 1: 0.4, 3: 0.3}}
    fractions = reproduce.recovery(final, "reward-free")  # seed 2 unfinished; on seed 3 the failure barely hurts
    assert fractions.keys() == {0, 1, 3} and fractions[0] == pytest.approx(0.5) and fractions[1] == pytest.approx(0.0)
    assert np.isnan(fractions[3])
    results = {agent: {s: {"final": [v]} for s, v in by_seed.items()} for agent, by_seed in final.items()}
    lines = "\n".join(reproduce.summarize("OrbitalNavigation-v0", results))
    assert "recovery of reward-free, \"dynamics\" (paper): 0.25 of the privileged gain" in lines
    assert "| zero-shot | 4 | 0.350 +- 0.112 |" in lines


@pytest.mark.parametrize("agent, freeze, anchor", [("reward-free", "dynamics", 0.0),
                                                    ("reward-free-anchored", "anchored", 0.0),
                                                    ("reward-free-policy-anchor", "dynamics", 10.0),
                                                    ("reward-free-anchored-policy-anchor", "anchored", 10.0),
                                                    ("privileged", "all", 0.0)])
def test_reproduce_paper_agents_adapt_with_their_freeze_and_anchor(agent, freeze, anchor, monkeypatch):
    """Each adapting agent of the comparison reaches ``adapt`` with its own freeze, and only the
    policy-anchored one with the protocol's anchor weight."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    reproduce = importlib.import_module("reproduce_paper")
    protocol = reproduce.PROTOCOLS["quick"]
    calls = []

    def fake_adapt(model, env, protocol_, mode, freeze=None, policy_anchor=0.0):
        calls.append((mode, freeze, policy_anchor))
        progress = ProgressCallback()
        progress.tracker = ProgressTracker(1, 0.1)
        return progress

    monkeypatch.setattr(reproduce, "load_for_adaptation", lambda *args: (None, None))
    monkeypatch.setattr(reproduce, "adapt", fake_adapt)
    monkeypatch.setattr(reproduce, "evaluation_env", lambda *args: None)
    monkeypatch.setattr(reproduce, "evaluate_progress", lambda model, env, episodes: np.full(episodes, 0.5))
    result = reproduce.run_agent(protocol, "PointReach", CHECKPOINT, 0, agent, "cpu", 2)
    mode = "privileged" if agent == "privileged" else "reward-free"
    assert calls == [(mode, freeze, anchor)] and protocol.policy_anchor == 10.0
    assert result["final"] == [0.5, 0.5]


def test_reproduce_paper_reports_every_finished_part_whichever_run_made_it(tmp_path, monkeypatch, capsys):
    """A run of one task or agent must not drop the others' rows from the CSVs (it used to write only
    its own), and seeds sort numerically."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    reproduce = importlib.import_module("reproduce_paper")
    with pytest.raises(SystemExit, match="no finished parts"):
        reproduce.main(["--preset", "quick", "--out", str(tmp_path), "--report"])
    part = {"minutes": [0.5, 1.0], "progress": [0.4, 0.6], "final": [0.5, 0.7], "wall_s": 1.0}
    for name in ("PointReach_nominal_seed0", "PointReach_reward-free_seed10", "PointReach_reward-free_seed2",
                 "PointReach_reward-free-anchored_seed0", "OrbitalNavigation-v0_zero-shot_seed1"):
        reproduce.cached(tmp_path / "parts" / f"{name}.json", lambda: part)
    results = reproduce.finished_parts(tmp_path)
    assert set(results) == {"OrbitalNavigation-v0", "PointReach"}
    assert list(results["PointReach"]) == ["nominal", "reward-free", "reward-free-anchored"]
    assert list(results["PointReach"]["reward-free"]) == [2, 10]
    reproduce.main(["--preset", "quick", "--tasks", "PointReach", "--out", str(tmp_path), "--report"])
    summary = (tmp_path / "summary.csv").read_text()
    assert "OrbitalNavigation-v0,zero-shot,1" in summary and "PointReach,reward-free,10" in summary
    assert (tmp_path / "progress_OrbitalNavigation-v0.png").exists()
