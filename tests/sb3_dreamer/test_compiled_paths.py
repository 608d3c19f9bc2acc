"""Every path the update compiles, built by the default inductor backend, against its eager self
on one replayed batch: the posterior loss, the replay critic loss, imagination with its noise drawn
up front, and the whole loss with its gradients (the scan's own steps: ``test_scan.py``)."""

from __future__ import annotations

import pytest
import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.update import LossScales, dreamer_loss
from sb3_dreamer.world_model import Latent
from tests.conftest import TEST_KWARGS

CLOSE = {"rtol": 1e-4, "atol": 1e-5}


@pytest.fixture(scope="module")
def model_and_batch():
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, compile=False, **TEST_KWARGS)
    model.fill_replay(96)
    torch.manual_seed(0)
    batch, _ = model.replay_buffer.sample(model.batch_size, model.batch_length + 1)
    yield model, batch
    model.policy.world_model.compile_loops(False)
    model.policy.behavior.compile_loops(False)


def _grads(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {n: p.grad.clone() for n, p in module.named_parameters() if p.grad is not None}


def _leaf_posterior(model: DreamerV3, batch) -> tuple[Latent, torch.Tensor]:
    policy, size = model.policy, model.policy.model_size
    start = Latent(batch["deter"][:, 0], batch["stoch"][:, 0].reshape(-1, size.stoch, size.classes))
    obs = {k: batch[k][:, 1:] for k in policy.world_model.encoder.keys}
    with torch.no_grad():
        post, logits = policy.world_model.rssm.observe(start, batch["action"][:, :-1],
                                                       policy.world_model.encoder(obs), batch["is_first"][:, 1:])
    return Latent(post.deter.requires_grad_(), post.stoch.requires_grad_()), logits.requires_grad_()


def test_compiled_posterior_loss_matches_eager(model_and_batch):
    model, batch = model_and_batch
    wm = model.policy.world_model
    post, logits = _leaf_posterior(model, batch)
    obs = {k: batch[k][:, 1:] for k in wm.encoder.keys}
    targets = {k: batch[k][:, 1:] for k in ("reward", "is_terminal")}
    results = []
    for fn in (wm.posterior_loss, torch.compile(wm.posterior_loss, dynamic=False)):
        wm.zero_grad(set_to_none=True)
        total, metrics = fn(post, logits, obs, targets, LossScales().world_model())
        inputs = torch.autograd.grad(total, [post.deter, post.stoch, logits], retain_graph=True)
        total.backward()
        results.append((total.detach(), metrics, inputs, _grads(wm)))
    (total_a, metrics_a, inputs_a, grads_a), (total_b, metrics_b, inputs_b, grads_b) = results
    torch.testing.assert_close(total_b, total_a, **CLOSE)
    for key in metrics_a:
        torch.testing.assert_close(metrics_b[key], metrics_a[key], **CLOSE, msg=key)
    for a, b in zip(inputs_a, inputs_b):
        torch.testing.assert_close(b, a, **CLOSE)
    assert grads_a.keys() == grads_b.keys() and grads_a
    for name in grads_a:
        torch.testing.assert_close(grads_b[name], grads_a[name], **CLOSE, msg=name)


def test_compiled_replay_loss_matches_eager(model_and_batch):
    model, batch = model_and_batch
    behavior = model.policy.behavior
    post, _ = _leaf_posterior(model, batch)
    feats = post.features()
    bootstrap = torch.randn(feats.shape[:2], generator=torch.Generator().manual_seed(3))
    seq = {k: batch[k][:, 1:] for k in ("reward", "is_last", "is_terminal")}
    results = []
    for fn in (behavior.replay_loss, torch.compile(behavior.replay_loss, dynamic=False)):
        behavior.zero_grad(set_to_none=True)
        loss = fn(feats, seq["reward"], seq["is_last"], seq["is_terminal"], bootstrap).mean()
        (feat_grad,) = torch.autograd.grad(loss, [post.deter], retain_graph=True)
        loss.backward()
        results.append((loss.detach(), feat_grad, _grads(behavior)))
    (loss_a, feat_a, grads_a), (loss_b, feat_b, grads_b) = results
    torch.testing.assert_close(loss_b, loss_a, **CLOSE)
    torch.testing.assert_close(feat_b, feat_a, **CLOSE)
    for name in grads_a:
        torch.testing.assert_close(grads_b[name], grads_a[name], **CLOSE, msg=name)


def test_compiled_imagination_matches_eager(model_and_batch):
    model, _ = model_and_batch
    policy, size = model.policy, model.policy.model_size
    gen = torch.Generator().manual_seed(4)
    start = Latent(torch.randn(16, size.deter, generator=gen),
                   torch.nn.functional.one_hot(torch.randint(0, size.classes, (16, size.stoch), generator=gen),
                                               size.classes).float())
    rollouts = []
    for enabled in (False, True):
        policy.behavior.compile_loops(enabled)
        torch.manual_seed(7)
        rollouts.append(policy.behavior.imagine(policy.world_model.rssm, start, 5))
    policy.behavior.compile_loops(False)
    for a, b in zip(*rollouts):
        torch.testing.assert_close(b, a, **CLOSE)


@pytest.mark.slow  # every path compiled once more: minutes of inductor builds on a CPU
def test_compiled_update_loss_and_gradients_match_eager(model_and_batch):
    model, batch = model_and_batch
    policy = model.policy
    retnorm = {k: v.clone() for k, v in policy.behavior.retnorm.state_dict().items()}  # the loss updates it
    results = []
    for enabled in (False, True):
        policy.behavior.retnorm.load_state_dict(retnorm)
        policy.world_model.compile_loops(enabled)
        policy.behavior.compile_loops(enabled)
        policy.zero_grad(set_to_none=True)
        torch.manual_seed(11)
        loss, post, _ = dreamer_loss(policy, batch, LossScales())
        loss.backward()
        results.append((loss.detach(), post.deter, _grads(policy)))
    (loss_a, deter_a, grads_a), (loss_b, deter_b, grads_b) = results
    torch.testing.assert_close(loss_b, loss_a, **CLOSE)
    torch.testing.assert_close(deter_b, deter_a, **CLOSE)
    assert grads_a.keys() == grads_b.keys()
    for name in grads_a:
        torch.testing.assert_close(grads_b[name], grads_a[name], rtol=1e-3, atol=1e-4, msg=name)
