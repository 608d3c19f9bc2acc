"""Reward term shapes and rotation helpers, against numpy versions of their TASKS.md formulas."""

from __future__ import annotations

import numpy as np
import warp as wp

from newton_tasks import geometry, rewards


@wp.kernel
def _terms_kernel(x: wp.array[float], out: wp.array2d[float]):
    i = wp.tid()
    v = x[i]
    out[i, 0] = rewards.linear(v, -2.0, 3.0)
    out[i, 1] = rewards.scaled(v, -2.0, 3.0)
    out[i, 2] = rewards.log_cosh(v, 4.0, 8.0)
    out[i, 3] = rewards.hyperbolic(v, 4.0, 2.0)
    out[i, 4] = rewards.gaussian_tracking(v, 1.0, 0.5, 8.0)
    out[i, 5] = rewards.threshold_above(v, 0.5, -16.0)
    out[i, 6] = rewards.soft_threshold(v, 0.5, 3.0, 4.0)


def test_reward_term_shapes_match_their_formulas():
    x = np.linspace(-30.0, 30.0, 241).astype(np.float32)
    out = wp.zeros((x.size, 7), dtype=float, device="cpu")
    wp.launch(_terms_kernel, dim=x.size, inputs=[wp.array(x, dtype=float, device="cpu")], outputs=[out], device="cpu")
    got = out.numpy()
    logcosh = np.log(np.cosh(np.abs(x).astype(np.float64)))
    expected = np.stack([
        np.clip(np.abs(x) * -2.0, -3.0, 3.0),
        np.clip(x * -2.0, -3.0, 3.0),
        np.clip(logcosh * 4.0, -8.0, 8.0),
        (1.0 - np.tanh(np.abs(x) / 2.0)) * 4.0,
        np.exp(-((x - 1.0) ** 2) / (2 * 0.5**2)) * 8.0,
        np.where(x > 0.5, -16.0, 0.0),
        4.0 * 0.5 * (1.0 + np.tanh((x - 0.5) * 3.0 / 2.0)),  # the logistic function, overflow-free
    ], axis=1)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)


@wp.kernel
def _rotation_kernel(q: wp.array[wp.quat], a: wp.array[wp.vec3], b: wp.array[wp.vec3], rpy: wp.array[wp.vec3],
                     r6: wp.array2d[float], between: wp.array[wp.quat], from_rpy: wp.array[wp.quat]):
    i = wp.tid()
    v = geometry.rot6d(q[i])
    for k in range(6):
        r6[i, k] = v[k]
    between[i] = geometry.quat_between(a[i], b[i])
    from_rpy[i] = geometry.quat_from_rpy(rpy[i][0], rpy[i][1], rpy[i][2])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(n, 4) xyzw unit quaternions -> (n, 3, 3) rotation matrices."""
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros((angle.size, 3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m[:, axis, axis] = 1.0
    m[:, i, i], m[:, i, j], m[:, j, i], m[:, j, j] = c, -s, s, c
    return m


def test_rotation_helpers():
    rng = np.random.default_rng(0)
    n = 64
    quats = rng.normal(size=(n, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    a = rng.normal(size=(n, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(n, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0] = -a[0]  # the opposite-vector branch
    rpy = rng.uniform(-np.pi, np.pi, (n, 3))
    f32 = lambda v, t: wp.array(v.astype(np.float32), dtype=t, device="cpu")  # noqa: E731
    r6 = wp.zeros((n, 6), dtype=float, device="cpu")
    between = wp.zeros(n, dtype=wp.quat, device="cpu")
    from_rpy = wp.zeros(n, dtype=wp.quat, device="cpu")
    wp.launch(_rotation_kernel, dim=n, device="cpu",
              inputs=[f32(quats, wp.quat), f32(a, wp.vec3), f32(b, wp.vec3), f32(rpy, wp.vec3)],
              outputs=[r6, between, from_rpy])
    matrices = quat_to_matrix(quats)
    np.testing.assert_allclose(r6.numpy(), np.concatenate([matrices[:, :, 0], matrices[:, :, 1]], axis=1), atol=1e-5)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", quat_to_matrix(between.numpy()), a), b, atol=1e-4)
    # roll about x first, then pitch about y, then yaw about z (fixed axes): R = Rz Ry Rx
    expected = axis_rotation(2, rpy[:, 2]) @ axis_rotation(1, rpy[:, 1]) @ axis_rotation(0, rpy[:, 0])
    np.testing.assert_allclose(quat_to_matrix(from_rpy.numpy()), expected, atol=1e-5)
