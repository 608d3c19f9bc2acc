"""The recipe's image encoder and decoder: stride-2 convolutions with RMSNorm and SiLU.

Widths follow the official ``simple`` encoder/decoder: stage ``i`` has ``depth * mults[i]``
channels and a ``kernel`` x ``kernel`` filter, normalised over channels per pixel. The official
default (``strided: False``) convolves at full resolution and max-pools; its ``strided: True``
option, used here, convolves with stride 2 instead, at a quarter of the FLOPs per stage.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from sb3_dreamer.nn import BlockLinear, Linear, NormLinear, RMSNorm, trunc_normal_fan_in_
from sb3_dreamer.presets import ModelSize

#: Channel groups of the decoder's block-diagonal projection from ``deter`` (official ``bspace``).
SPATIAL_BLOCKS = 8


class ChannelRMSNorm(RMSNorm):
    """RMSNorm over the channels of each pixel of an (N, C, H, W) map, with a learned scale."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.movedim(1, -1)).movedim(-1, 1)


class Conv2d(nn.Conv2d):
    """A stride-2 'same' convolution with DreamerV3's initialisation (zero bias, fan-in weights)."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int) -> None:
        super().__init__(in_channels, out_channels, kernel, stride=2, padding=kernel // 2)

    def reset_parameters(self) -> None:
        trunc_normal_fan_in_(self.weight, self.in_channels * math.prod(self.kernel_size))
        nn.init.zeros_(self.bias)


class ConvTranspose2d(nn.ConvTranspose2d):
    """A stride-2 transposed convolution that doubles each side, initialised like :class:`Conv2d`."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int) -> None:
        super().__init__(in_channels, out_channels, kernel, stride=2, padding=kernel // 2, output_padding=1)

    def reset_parameters(self) -> None:
        trunc_normal_fan_in_(self.weight, self.in_channels * math.prod(self.kernel_size))
        nn.init.zeros_(self.bias)


def depths(size: ModelSize, stages: int) -> list[int]:
    """Channels of each of ``stages`` stages."""
    return [size.depth * mult for mult in size.cnn_mults[:stages]]


class ImageEncoder(nn.Module):
    """(N, C, H, W) images in [-0.5, 0.5] -> flat tokens, through ``stages`` stride-2 stages."""

    def __init__(self, channels: int, resolution: tuple[int, int], stages: int, size: ModelSize) -> None:
        super().__init__()
        widths = [channels, *depths(size, stages)]
        layers: list[nn.Module] = []
        for a, b in itertools.pairwise(widths):
            layers += [Conv2d(a, b, size.kernel), ChannelRMSNorm(b), nn.SiLU()]
        self.net = nn.Sequential(*layers)
        self.out_features = widths[-1] * math.prod(side >> stages for side in resolution)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).flatten(1)


class ImageDecoder(nn.Module):
    """Latent ``deter`` and flat ``stoch`` -> (N, C, H, W) images in [0, 1] (sigmoid output).

    As in the official decoder, ``deter`` reaches the smallest feature map through a
    block-diagonal layer (each block writes one group of channels) and ``stoch`` through a
    two-layer MLP; their sum is normalised, then each stride-2 transposed stage doubles the sides.
    """

    def __init__(self, channels: int, resolution: tuple[int, int], stages: int, size: ModelSize) -> None:
        super().__init__()
        widths = depths(size, stages)
        self.map_shape = (widths[-1], *(side >> stages for side in resolution))
        cells = math.prod(self.map_shape)
        self.from_deter = BlockLinear(size.deter, cells, math.gcd(SPATIAL_BLOCKS, widths[-1], size.deter))
        self.from_stoch = nn.Sequential(NormLinear(size.stoch * size.classes, 2 * size.units),
                                        Linear(2 * size.units, cells))
        self.map_norm = ChannelRMSNorm(widths[-1])
        layers: list[nn.Module] = []
        for a, b in itertools.pairwise(widths[::-1]):
            layers += [ConvTranspose2d(a, b, size.kernel), ChannelRMSNorm(b), nn.SiLU()]
        layers += [ConvTranspose2d(widths[0], channels, size.kernel), nn.Sigmoid()]
        self.net = nn.Sequential(*layers)

    def forward(self, deter: torch.Tensor, stoch: torch.Tensor) -> torch.Tensor:
        x = (self.from_deter(deter) + self.from_stoch(stoch)).reshape(-1, *self.map_shape)
        return self.net(nn.functional.silu(self.map_norm(x)))
