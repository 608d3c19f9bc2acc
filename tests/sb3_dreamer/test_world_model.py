"""The RSSM's recurrent core against the recipe's per-block formula, and the recipe's initialisation."""

import math

import pytest
import torch
from torch import nn

from sb3_dreamer.nn import _TRUNC_STD, Linear
from sb3_dreamer.presets import SIZES
from sb3_dreamer.world_model import SequenceModel


def recipe_step(model: SequenceModel, deter, stoch, action):
    """The 2025 block GRU written out per block, as in the official ``rssm.py``."""
    g = model.blocks
    action = action / torch.clamp(action.abs(), min=1.0)
    inputs = torch.cat([model.deter_in(deter), model.stoch_in(stoch.flatten(-2)), model.action_in(action)], -1)
    blocks = [torch.cat([d, inputs], -1) for d in deter.chunk(g, -1)]
    hidden = torch.cat([x @ w for x, w in zip(blocks, model.hidden.weight.unbind(0))], -1) + model.hidden.bias
    x = nn.functional.silu(model.hidden_norm(hidden))
    gates = torch.cat([c @ w for c, w in zip(x.chunk(g, -1), model.gates.weight.unbind(0))], -1) + model.gates.bias
    reset, cand, update = gates.reshape(-1, g, 3, model.deter // g).unbind(2)
    reset, cand, update = (t.reshape(-1, model.deter) for t in (reset, cand, update))
    cand = torch.tanh(torch.sigmoid(reset) * cand)
    update = torch.sigmoid(update - 1.0)
    return update * cand + (1.0 - update) * deter


@pytest.mark.parametrize("dense", [True, False])
def test_assembled_step_matches_the_per_block_recipe(dense, monkeypatch):
    if not dense:
        monkeypatch.setattr(SequenceModel, "DENSE_LIMIT", {})
    torch.manual_seed(0)
    size = SIZES["debug"]
    model = SequenceModel(size, action_dim=3)
    for p in model.parameters():  # away from the init's zero biases and unit scales
        p.data.add_(0.1 * torch.randn_like(p))
    deter = torch.randn(5, size.deter)
    stoch = nn.functional.one_hot(torch.randint(0, size.classes, (5, size.stoch)), size.classes).float()
    action = 2.0 * torch.randn(5, 3)
    ours = model(deter, stoch, action)
    torch.testing.assert_close(ours, recipe_step(model, deter, stoch, action), rtol=1e-5, atol=1e-5)
    ours.square().sum().backward()
    grads = [p.grad.clone() for p in model.parameters()]
    model.zero_grad()
    recipe_step(model, deter, stoch, action).square().sum().backward()
    for ours_grad, p in zip(grads, model.parameters()):
        torch.testing.assert_close(ours_grad, p.grad, rtol=1e-4, atol=1e-5)


def test_split_input_projection_matches_the_dense_step(monkeypatch):
    # Above DENSE_LIMIT the deter projection runs as its own matmul instead of one block-diagonal
    # matmul over [deter, stoch, action]: the same step, values and gradients.
    torch.manual_seed(1)
    size = SIZES["debug"]
    model = SequenceModel(size, action_dim=3)
    for p in model.parameters():
        p.data.add_(0.1 * torch.randn_like(p))
    deter = torch.randn(6, size.deter, requires_grad=True)
    stoch = nn.functional.one_hot(torch.randint(0, size.classes, (6, size.stoch)), size.classes).float()
    action = 2.0 * torch.randn(6, 3)
    results = []
    for limit in ({"cpu": 1 << 30}, {}):
        monkeypatch.setattr(SequenceModel, "DENSE_LIMIT", limit)
        step = model.stepper()
        assert step.dense is bool(limit)
        out = step(deter, stoch.flatten(-2), action)
        grads = torch.autograd.grad(out.square().sum(), [deter, *model.parameters()])
        results.append((out, grads))
    (dense_out, dense_grads), (split_out, split_grads) = results
    torch.testing.assert_close(split_out, dense_out, rtol=1e-5, atol=1e-6)
    for a, b in zip(split_grads, dense_grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


def test_block_linear_init_uses_the_full_fan_in():
    # The official BlockLinear's fan-in is the whole input width (its kernel's fans count the
    # blocks), so every block starts with std 1 / sqrt(in_features), truncated at two sigma.
    model = SequenceModel(SIZES["size1m"], action_dim=3)
    for layer, fan_in in ((model.hidden, 512 + 3 * 64 * 8), (model.gates, 512)):
        weight = layer.weight.detach()
        std = 1.0 / math.sqrt(fan_in)
        assert abs(weight.std().item() / std - 1.0) < 0.03  # >= 65 K samples: ~0.3% sampling error
        assert weight.abs().max().item() <= 2.0 * std / _TRUNC_STD


@pytest.mark.parametrize("outscale", [1.0, 0.1, 0.01])
def test_output_layer_std_scales_linearly_with_outscale(outscale):
    # The official Linear multiplies its initial kernel by outscale: std outscale / sqrt(fan-in).
    torch.manual_seed(0)
    weight = Linear(256, 512, outscale=outscale).weight.detach()
    assert abs(weight.std().item() / (outscale / 16.0) - 1.0) < 0.03
