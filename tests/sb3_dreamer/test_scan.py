"""The posterior scan (one autograd node, hand-written backward) against autograd through the
per-step loop: same outputs, same gradients for every parameter and input."""

from __future__ import annotations

import pytest
import torch

import sb3_dreamer.world_model as world_model
from sb3_dreamer.presets import SIZES
from sb3_dreamer.scan import ScanSteps
from sb3_dreamer.world_model import RSSM, Latent

B, T, TOKENS, ACTIONS = 3, 6, 20, 5


def _inputs(size, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    tokens = torch.randn(B, T, TOKENS, generator=gen, requires_grad=True)
    actions = (torch.randn(B, T, ACTIONS, generator=gen) * 1.5).requires_grad_()  # some beyond the unit bound
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[0, 0] = is_first[1, 3] = is_first[2, 5] = True
    start = Latent(torch.randn(B, size.deter, generator=gen),
                   torch.nn.functional.one_hot(torch.randint(0, size.classes, (B, size.stoch), generator=gen),
                                               size.classes).float())
    return start, actions, tokens, is_first


def _loop_with_noise(rssm: RSSM, start, actions, tokens, is_first, gumbel, monkeypatch):
    """``RSSM.observe``'s autograd loop, sampling with the scan's noise (time-major ``gumbel``)."""
    steps = iter(gumbel)

    def sample(log_probs: torch.Tensor) -> torch.Tensor:
        index = torch.argmax(log_probs + next(steps), -1)
        hard = torch.nn.functional.one_hot(index, log_probs.shape[-1]).to(log_probs.dtype)
        probs = log_probs.exp()
        return hard + probs - probs.detach()

    monkeypatch.setattr(world_model, "sample_onehot", sample)
    step = rssm.sequence_model.stepper()
    state, deters, stochs, logits = start, [], [], []
    for t in range(T):
        state, logit = rssm.observe_step(state, actions[:, t], tokens[:, t], is_first[:, t], step=step)
        deters.append(state.deter)
        stochs.append(state.stoch)
        logits.append(logit)
    return torch.stack(deters, 1), torch.stack(stochs, 1), torch.stack(logits, 1)


@pytest.mark.parametrize("size_name", ["debug", "size1m"])
@pytest.mark.parametrize("compiled", [False, True])
def test_scan_matches_autograd_through_the_loop(size_name, compiled, monkeypatch):
    size = SIZES[size_name]
    torch.manual_seed(0)
    rssm = RSSM(size, TOKENS, ACTIONS, unimix=0.01)
    if compiled:
        rssm.scan_steps = ScanSteps.compiled()
    start, actions, tokens, is_first = _inputs(size)
    weights = torch.Generator().manual_seed(1)
    targets = [torch.randn(B, T, size.deter, generator=weights),
               torch.randn(B, T, size.stoch, size.classes, generator=weights),
               torch.randn(B, T, size.stoch, size.classes, generator=weights)]

    def loss_and_grads(outputs):
        loss = sum((o * w).sum() for o, w in zip(outputs, targets)) + outputs[2].square().sum()
        inputs = [*rssm.parameters(), tokens, actions]
        grads = torch.autograd.grad(loss, inputs, allow_unused=True)
        return [torch.zeros_like(p) if g is None else g for p, g in zip(inputs, grads)]

    torch.manual_seed(5)
    post, logits = rssm.observe_scan(start, actions, tokens, is_first)
    scan_out = (post.deter, post.stoch, logits)
    scan_grads = loss_and_grads(scan_out)
    torch.manual_seed(5)
    uniform = torch.rand(B, T, size.stoch, size.classes).clamp_(1e-20, 1.0)
    gumbel = -torch.log(-torch.log(uniform)).transpose(0, 1)
    loop_out = _loop_with_noise(rssm, start, actions, tokens, is_first, gumbel, monkeypatch)
    loop_grads = loss_and_grads(loop_out)

    for a, b in zip(scan_out, loop_out):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    names = [n for n, _ in rssm.named_parameters()] + ["tokens", "actions"]
    for name, a, b in zip(names, scan_grads, loop_grads):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4, msg=lambda m, name=name: f"{name}: {m}")


def test_scan_skips_frozen_parameters_and_runs_without_grad():
    size = SIZES["debug"]
    rssm = RSSM(size, TOKENS, ACTIONS, unimix=0.01)
    rssm.posterior.requires_grad_(False)
    start, actions, tokens, is_first = _inputs(size)
    post, logits = rssm.observe_scan(start, actions, tokens, is_first)
    logits.sum().backward()
    assert all(p.grad is None for p in rssm.posterior.parameters())
    assert rssm.sequence_model.gates.weight.grad is not None
    with torch.no_grad():
        post, logits = rssm.observe_scan(start, actions, tokens, is_first)
    assert not logits.requires_grad and post.deter.shape == (B, T, size.deter)
