"""Network building blocks of DreamerV3: RMSNorm + SiLU layers with truncated-normal fan-in init."""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

# Standard deviation of a unit normal truncated to [-2, 2]; dividing by it restores unit variance.
_TRUNC_STD = 0.87962566103423978


def trunc_normal_fan_in_(weight: torch.Tensor, fan_in: int, scale: float = 1.0) -> torch.Tensor:
    """Initialise ``weight`` with std ``scale / sqrt(fan_in)`` from a normal truncated at 2 sigma.

    ``scale`` is the official recipe's ``outscale``, which multiplies the weights (so the std, not
    the variance): 0 gives zeros (reward and critic outputs), 0.01 the actor's small outputs.
    """
    if scale == 0.0:
        return nn.init.zeros_(weight)
    std = scale / math.sqrt(fan_in) / _TRUNC_STD
    return nn.init.trunc_normal_(weight, 0.0, std, -2.0 * std, 2.0 * std)


def rms_norm(x: torch.Tensor, scale: torch.Tensor, eps: float) -> torch.Tensor:
    """Root-mean-square normalisation over the last axis in float32, times ``scale``, in x's dtype."""
    if scale.shape == x.shape[-1:]:
        return torch.nn.functional.rms_norm(x.float(), scale.shape, scale, eps).to(x.dtype)
    return (torch.nn.functional.rms_norm(x.float(), x.shape[-1:], eps=eps) * scale).to(x.dtype)


class RMSNorm(nn.Module):
    """Root-mean-square normalisation over the last axis with a learned scale."""

    def __init__(self, dim: int, eps: float = 1e-4) -> None:
        super().__init__()
        self.eps = eps
        self.scale = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return rms_norm(x, self.scale, self.eps)


class Linear(nn.Linear):
    """A dense layer with DreamerV3's initialisation (zero bias, trunc-normal fan-in weights)."""

    def __init__(self, in_features: int, out_features: int, outscale: float = 1.0) -> None:
        self.outscale = outscale
        super().__init__(in_features, out_features)

    def reset_parameters(self) -> None:
        trunc_normal_fan_in_(self.weight, self.in_features, self.outscale)
        nn.init.zeros_(self.bias)


class NormLinear(nn.Sequential):
    """Linear -> RMSNorm -> SiLU, the hidden layer used everywhere in DreamerV3."""

    def __init__(self, in_features: int, out_features: int) -> None:
        super().__init__(Linear(in_features, out_features), RMSNorm(out_features), nn.SiLU())


class MLP(nn.Sequential):
    """``layers`` hidden NormLinear layers of ``units`` each (no output layer)."""

    def __init__(self, in_features: int, units: int, layers: int) -> None:
        dims = [in_features] + [units] * layers
        super().__init__(*[NormLinear(a, b) for a, b in itertools.pairwise(dims)])
        self.out_features = dims[-1]


class BlockLinear(nn.Module):
    """A block-diagonal dense layer: ``blocks`` independent Linear maps over equal slices.

    This is the recurrent core of the 2025 RSSM: a GRU whose hidden state is split into blocks
    keeps its width with ``blocks`` times fewer weights and FLOPs. The weights are initialised with
    the full ``in_features`` as fan-in, as the official ``BlockLinear`` does (its fan-in counts the
    blocks too), not the ``in_features // blocks`` that each output actually sees.
    """

    def __init__(self, in_features: int, out_features: int, blocks: int) -> None:
        super().__init__()
        if in_features % blocks or out_features % blocks:
            raise ValueError(f"features {in_features}->{out_features} not divisible by {blocks} blocks")
        self.blocks = blocks
        self.weight = nn.Parameter(torch.empty(blocks, in_features // blocks, out_features // blocks))
        self.bias = nn.Parameter(torch.zeros(out_features))
        trunc_normal_fan_in_(self.weight, in_features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return block_matmul(x, self.weight) + self.bias


def block_matmul(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``x`` (..., g * i) times the block-diagonal matrix of ``weight`` (g, i, o): (..., g * o)."""
    blocks = weight.shape[0]
    lead = x.shape[:-1]
    x = x.reshape(-1, blocks, x.shape[-1] // blocks).transpose(0, 1)
    return torch.bmm(x, weight).transpose(0, 1).reshape(*lead, -1)
