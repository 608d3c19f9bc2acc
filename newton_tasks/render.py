"""Headless RGB rendering of one world with Newton's ray-traced ``SensorCamera`` (runs on CPU too)."""

from __future__ import annotations

from collections.abc import Sequence

import newton
import numpy as np
import warp as wp
from newton.sensors import SensorCamera


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)) -> wp.transformf:
    """Camera transform at ``eye`` looking at ``target`` (camera looks along its -Z, +Y up)."""
    eye_v = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye_v
    if np.linalg.norm(forward) < 1e-9:
        raise ValueError("camera eye and target coincide")
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down: any right vector
        right = np.cross(forward, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    rotation = wp.quat_from_matrix(wp.mat33(*np.stack([right, cam_up, -forward], axis=1).ravel().tolist()))
    return wp.transformf(wp.vec3f(*eye_v.tolist()), rotation)


class Renderer:
    """Renders one chosen world of a model to an ``(height, width, 3)`` uint8 image."""

    def __init__(self, model: newton.Model, width: int = 256, height: int = 192, fov: float = 1.0):
        self.model = model
        self.camera = SensorCamera(model)
        self.camera.create_default_light()
        device = model.device
        self.rays = SensorCamera.compute_camera_rays_pinhole(width, height, camera_fov=fov, device=device)
        self.transform = wp.zeros(1, dtype=wp.transformf, device=device)
        self.world = wp.zeros(1, dtype=wp.int32, device=device)
        self.color = self.camera.allocate_image_color(1, width, height)
        self.shape = (height, width)

    def render(self, state: newton.State, world: int, eye: Sequence[float], target: Sequence[float]) -> np.ndarray:
        """RGB image of ``world`` seen from ``eye`` looking at ``target``."""
        if not 0 <= world < self.model.world_count:
            raise IndexError(f"world {world} out of range for {self.model.world_count} worlds")
        self.model.bvh_refit_shapes(state)
        self.transform.assign([look_at(eye, target)])
        self.world.assign(np.array([world], dtype=np.int32))
        self.camera.update(state, self.transform, self.rays, color_image=self.color, world_indices=self.world)
        rgba = self.color.numpy().view(np.uint8).reshape(*self.shape, 4)
        return np.ascontiguousarray(rgba[..., :3])
