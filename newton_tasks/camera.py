"""A camera observation: every world rendered on the simulation device, one view per world.

Each world is seen from the task's camera (:meth:`~newton_tasks.task.Task.camera`) as placed when
the env is built, a fixed viewpoint per world; images stay packed RGBA in a Warp array on the
device, and torch reads their RGB channels through a view, so nothing passes through the host
until SB3's numpy ``step`` asks for it.
"""

from __future__ import annotations

import newton
import torch
import warp as wp
from newton.sensors import SensorCamera

from .render import look_at
from .validation import check_int

#: Observation key of the camera image.
IMAGE_KEY = "image"

_PRESERVE = wp.constant(int(SensorCamera.WorldRenderFlag.DISABLE_PRESERVE))


@wp.kernel
def _views_kernel(mask: wp.array[wp.bool], views: wp.array[wp.int32]):
    """View ``w`` renders world ``w`` where ``mask`` is set and leaves its pixels as they are elsewhere."""
    w = wp.tid()
    views[w] = wp.where(mask[w], w, _PRESERVE)


@wp.kernel
def _copy_images_kernel(src: wp.array3d[wp.uint32], keep: wp.array[wp.bool], dst: wp.array3d[wp.uint32]):
    """Copy the pixels of the worlds where ``keep`` is not set."""
    w, y, x = wp.tid()
    if not keep[w]:
        dst[w, y, x] = src[w, y, x]


def check_camera(camera: object) -> tuple[int, int] | None:
    """``camera`` as ``(width, height)`` in pixels, or ``None`` for no camera observation."""
    if camera is None:
        return None
    if not isinstance(camera, (tuple, list)) or len(camera) != 2:
        raise TypeError(f"camera must be (width, height) in pixels or None, got {camera!r}")
    return check_int("camera width", camera[0], low=1), check_int("camera height", camera[1], low=1)


class WorldCamera:
    """Renders all worlds of ``model`` at ``width`` x ``height`` into :attr:`color` (packed RGBA)."""

    def __init__(self, model: newton.Model, viewpoints: list, width: int, height: int) -> None:
        self.model = model
        self.viewpoints = list(viewpoints)  # (eye, target) of each world
        self.sensor = SensorCamera(model)
        self.sensor.create_default_light()
        device = model.device
        self.rays = SensorCamera.compute_camera_rays_pinhole(width, height, camera_fov=1.0, device=device)
        self.transforms = wp.array([look_at(eye, target) for eye, target in viewpoints], dtype=wp.transformf,
                                   device=device)
        self.views = wp.zeros(model.world_count, dtype=wp.int32, device=device)
        self.color = self.sensor.allocate_image_color(model.world_count, width, height)
        self.shape = (height, width)

    def render(self, state: newton.State, mask: wp.array) -> None:
        """Render the worlds where ``mask`` is set; the others keep their image (graph-capturable)."""
        wp.launch(_views_kernel, dim=self.model.world_count, device=self.model.device, inputs=[mask, self.views])
        self.model.bvh_refit_shapes(state)
        self.sensor.update(state, self.transforms, self.rays, color_image=self.color, world_indices=self.views)

    def copy_into(self, dst: wp.array, keep: wp.array) -> None:
        """Copy the images into ``dst`` (same shape), except in the worlds where ``keep`` is set."""
        wp.launch(_copy_images_kernel, dim=self.color.shape, device=self.model.device, inputs=[self.color, keep, dst])


def rgb_view(color: wp.array) -> torch.Tensor:
    """(W, H, Wd, 3) uint8 torch view of a packed RGBA image array, on its device."""
    return wp.to_torch(color).view(torch.uint8).unflatten(-1, (-1, 4))[..., :3]
