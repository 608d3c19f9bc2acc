"""Which observation keys are images and which are vectors, and how each is stored.

A key is an image as SB3 decides (``is_image_space``): a 3-D uint8 Box in [0, 255], channel-first
or channel-last, the smallest axis being the channels (SB3's ``VecTransposeImage`` convention). A
3-D float Box in [0, 1] is an image already scaled to [0, 1] (SB3's ``normalize_images=False``).
Any other 3-D Box is an error naming the key. Images are held channel-first in their own dtype,
so a uint8 image takes one byte per pixel in the replay; vectors are held flat in float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space

#: Key used for a plain Box observation space.
BOX_KEY = "observation"

#: Most stride-2 stages of the image encoder (the recipe's four) and the fewest pixels a side keeps.
MAX_STAGES, MIN_RESOLUTION = 4, 3


@dataclass(frozen=True)
class ObservationSpec:
    """One observation key as the agent holds it: ``shape`` per step, ``(dim,)`` for a vector or
    ``(C, H, W)`` for an image, and its ``dtype``; ``channels_last`` is the env's image layout."""

    shape: tuple[int, ...]
    dtype: torch.dtype
    image: bool = False
    channels_last: bool = False

    @property
    def pixel_scale(self) -> float:
        """The factor that brings a stored image to [0, 1]."""
        return 1.0 / 255.0 if self.dtype == torch.uint8 else 1.0

    @property
    def env_shape(self) -> tuple[int, ...]:
        """An image's shape in the env's layout, (H, W, C) when channel-last."""
        channels, height, width = self.shape
        return (height, width, channels) if self.channels_last else self.shape


def stages(height: int, width: int) -> int:
    """Stride-2 stages for an image: the recipe's four, fewer where a side would drop below
    :data:`MIN_RESOLUTION` pixels or stop being even (64x64 -> 4, 32x32 -> 3, 16x16 -> 2)."""
    count = 0
    while (count < MAX_STAGES and height % 2 == 0 and width % 2 == 0
           and min(height, width) // 2 >= MIN_RESOLUTION):
        height, width, count = height // 2, width // 2, count + 1
    return count


def image_shape(specs: dict[str, ObservationSpec]) -> tuple[int, int, int]:
    """(C, H, W) of the image keys' channels stacked (they share one resolution)."""
    images = [spec.shape for spec in specs.values() if spec.image]
    return (sum(shape[0] for shape in images), *images[0][1:])


def observation_specs(space: spaces.Space) -> dict[str, ObservationSpec]:
    """The spec of every key of a Box or Dict space, or a clear error for what is not supported."""
    if isinstance(space, spaces.Box):
        items = {BOX_KEY: space}
    elif isinstance(space, spaces.Dict):
        items = dict(space.spaces)
    else:
        raise TypeError(f"DreamerV3 supports Box or Dict observation spaces, not {type(space).__name__}")
    specs = {}
    for key, sub in items.items():
        if isinstance(sub, spaces.Dict):
            raise TypeError(f"observation key {key!r} is a nested Dict; flatten it first")
        if not isinstance(sub, spaces.Box):
            raise TypeError(f"observation key {key!r} is {type(sub).__name__}; only Box entries are supported")
        if len(sub.shape) == 3:
            specs[key] = _image_spec(key, sub)
        elif len(sub.shape) in (1, 2):
            specs[key] = ObservationSpec((math.prod(sub.shape),), torch.float32)
        else:
            raise TypeError(f"observation key {key!r} has shape {sub.shape}; expected a 1-D or 2-D vector "
                            "or a 3-D image")
    resolutions = {key: spec.shape[1:] for key, spec in specs.items() if spec.image}
    if len(set(resolutions.values())) > 1:
        raise ValueError(f"image keys have different resolutions {resolutions}: the encoder stacks their "
                         "channels, so resize them to one (H, W)")
    return specs


def _image_spec(key: str, space: spaces.Box) -> ObservationSpec:
    if is_image_space(space):
        dtype = torch.uint8
    elif np.issubdtype(space.dtype, np.floating) and np.all(space.low == 0.0) and np.all(space.high == 1.0):
        dtype = torch.float32
    else:
        raise ValueError(f"observation key {key!r} is a 3-D Box of {space.dtype} in [{np.min(space.low):g}, "
                         f"{np.max(space.high):g}]: an image is uint8 in [0, 255] or float in [0, 1] (a 1-D or "
                         "2-D Box for vectors)")
    smallest = int(np.argmin(space.shape))
    if smallest == 1:
        raise ValueError(f"observation key {key!r} has shape {space.shape}, whose smallest axis is the middle "
                         "one: an image is (C, H, W) or (H, W, C)")
    channels_last = smallest == 2
    channels, height, width = (space.shape[2], *space.shape[:2]) if channels_last else space.shape
    if stages(height, width) == 0:
        raise ValueError(f"image {key!r} is {height}x{width}: the encoder halves it with stride-2 convolutions "
                         f"down to at least {MIN_RESOLUTION}x{MIN_RESOLUTION}, so both sides must be even and "
                         f"at least {2 * MIN_RESOLUTION}")
    return ObservationSpec((channels, height, width), dtype, image=True, channels_last=channels_last)


def image_to_tensor(key: str, value: np.ndarray, spec: ObservationSpec, device: torch.device) -> torch.Tensor:
    """A batch of images in either layout -> (n, C, H, W) in the spec's dtype on ``device``.

    Values outside the image's range, non-integers for uint8, NaN or inf are errors.
    """
    value = np.asarray(value)
    if value.dtype != np.uint8 or spec.dtype != torch.uint8:
        if not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
            raise ValueError(f"observation {key!r} holds non-finite or non-numeric pixels")
        high = 255 if spec.dtype == torch.uint8 else 1.0
        if value.min(initial=0) < 0 or value.max(initial=0) > high:
            raise ValueError(f"observation {key!r} has pixels in [{value.min():g}, {value.max():g}]; this image "
                             f"key takes [0, {high}]")
        if spec.dtype == torch.uint8 and not np.array_equal(value, np.round(value)):
            raise ValueError(f"observation {key!r} has fractional pixels; this image key is uint8")
    channels, height, width = spec.shape
    other = spec.shape if spec.channels_last else (height, width, channels)
    if value.ndim in (3, 4) and value.shape[-3:] == spec.env_shape:
        channels_last = spec.channels_last
    elif value.ndim in (3, 4) and value.shape[-3:] == other:
        channels_last = not spec.channels_last
    else:
        raise ValueError(f"observation {key!r} has shape {value.shape}; expected {spec.env_shape} or "
                         f"(n_envs, *{spec.env_shape}), channel-first or channel-last")
    tensor = torch.as_tensor(value.reshape(-1, *value.shape[-3:]), device=device).to(spec.dtype)
    return tensor.permute(0, 3, 1, 2).contiguous() if channels_last else tensor
