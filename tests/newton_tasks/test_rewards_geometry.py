"""Reward term shapes and rotation helpers, against numpy versions of their TASKS.md formulas."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from newton_tasks import geometry, rewards
from newton_tasks.tasks import orbital_navigation, planetary_traversal, screwdriving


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


# ---------------------------------------------------------------- each task's reward against SRB's numbers
def np_logcosh(x):
    return np.log(np.cosh(np.abs(x).astype(np.float64)))


def np_hyperbolic(e, w, s):
    return (1.0 - np.tanh(np.abs(e) / s)) * w


@wp.kernel
def _orbital_kernel(x: wp.array2d[float], out: wp.array2d[float]):
    i = wp.tid()
    out[i, 0] = orbital_navigation.orbital_reward(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], 1.0)
    out[i, 1] = orbital_navigation.orbital_progress(x[i, 3])


def test_orbital_reward_terms_and_weights_are_srbs():
    rng = np.random.default_rng(0)
    n = 512
    rate, magnitude, omega = rng.uniform(0, 4, n), rng.uniform(0, 1, n), rng.uniform(0, 3, n)
    d, v = rng.choice([rng.uniform(0, 0.5, n), rng.uniform(0, 5, n)], axis=0), rng.uniform(0, 2, n)
    x = np.stack([rate, magnitude, omega, d, v], 1).astype(np.float32)
    out = wp.zeros((n, 2), dtype=float, device="cpu")
    wp.launch(_orbital_kernel, dim=n, inputs=[wp.array(x, dtype=float, device="cpu")], outputs=[out], device="cpu")
    p = np.exp(-d**2 / (2 * 0.5**2))
    expected = (np.clip(-4 * np_logcosh(rate), -8, 8) + np.clip(-1 * np_logcosh(magnitude), -4, 4)
                + np.clip(-2 * np_logcosh(omega), -8, 8) + np.clip(-(d**2), -8, 8)
                + np.clip(-4 * np_logcosh(p * v), -8, 8) + np_hyperbolic(d, 4, 2) + np.clip(8 * p, -8, 8)
                + np.clip(8 * p * np.exp(-rate / (2 * 0.3**2)), -8, 8))
    np.testing.assert_allclose(out.numpy()[:, 0], expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(out.numpy()[:, 1], p, rtol=1e-5, atol=1e-6)
    assert orbital_navigation.REWARD_NORMALISER == 52.0


@wp.kernel
def _screw_kernel(x: wp.array2d[float], out: wp.array[float]):
    i = wp.tid()
    out[i] = screwdriving.screwdriving_reward(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], x[i, 6],
                                              x[i, 7], x[i, 8], x[i, 9], x[i, 10])


def srb_screwdriving_reward(rate, torque_sq, acc_sq, plate, down, d, tool_force, spin, drift, up, remaining):
    """TASKS.md section 3 (SRB), written out term by term."""
    far = drift > 0.075
    return (np.clip(-0.1 * rate, -4, 4) + np.clip(-2.5e-5 * torque_sq, -4, 4) + np.clip(-5e-4 * acc_sq, -4, 4)
            + np.where(plate > 10.0, -0.5, 0.0) + 8 * np.exp(-(down - 1) ** 2 / (2 * 0.04**2))
            - 64 * np.tanh((1 - up) / 0.05)
            + np_hyperbolic(d, 12, 0.4) + np_hyperbolic(d, 32, 0.02) + np_hyperbolic(d, 512, 0.005)
            + 4 / (1 + np.exp(-(tool_force - 5.0))) + np.clip(128 * spin / np.pi, -128, 128)
            + np.where(far, -256.0, 0.0)
            + np.where(~far & (up > 0.99), 2048 * (1 - np.tanh(np.maximum(remaining, 0) / 0.00075)), 0.0))


def test_screwdriving_reward_terms_and_weights_are_srbs():
    rng = np.random.default_rng(1)
    n = 1024
    x = np.stack([
        rng.uniform(0, 8, n), rng.uniform(0, 3e5, n), rng.uniform(0, 1e4, n), rng.uniform(0, 20, n),
        rng.uniform(0.8, 1, n), rng.uniform(0, 0.1, n), rng.uniform(0, 10, n), rng.uniform(-20, 20, n),
        rng.choice([0.0, 0.05, 0.1], n), rng.choice([1.0, 0.995, 0.9], n), rng.uniform(-1e-4, 4e-3, n),
    ], 1).astype(np.float32)
    out = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(_screw_kernel, dim=n, inputs=[wp.array(x, dtype=float, device="cpu")], outputs=[out], device="cpu")
    expected = srb_screwdriving_reward(*x.astype(np.float64).T)
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-4, atol=2e-3)  # spins past pi rad/s saturate at 128


def test_screwdriving_normaliser_is_srbs_rule():
    """max(best, |worst|) per step: best 8 + 12 + 32 + 512 + 4 + 128 + 2048, worst 4 + 4 + 4 + 0.5 + 64 + 256."""
    assert screwdriving.REWARD_PER_STEP_NORMALISER == 2744.0


@wp.kernel
def _traversal_kernel(x: wp.array2d[float], speed_tolerance: float, out: wp.array2d[float]):
    i = wp.tid()
    out[i, 0] = planetary_traversal.traversal_reward(x[i, 0], x[i, 1], x[i, 2], x[i, 3], 0.15, speed_tolerance)
    out[i, 1] = planetary_traversal.traversal_progress(x[i, 4], x[i, 1], x[i, 5], 0.15)


def run_traversal(x: np.ndarray, speed_tolerance: float = 0.05) -> np.ndarray:
    out = wp.zeros((len(x), 2), dtype=float, device="cpu")
    wp.launch(_traversal_kernel, dim=len(x), inputs=[wp.array(np.asarray(x, np.float32), dtype=float, device="cpu"),
                                                     speed_tolerance], outputs=[out], device="cpu")
    return out.numpy()


@pytest.mark.parametrize("speed_tolerance", [0.05, 0.01])
def test_traversal_reward_terms_and_weights_are_srbs(speed_tolerance):
    """SRB's five terms; ``speed_tolerance`` 0.05 is SRB's own shortfall tolerance."""
    rng = np.random.default_rng(2)
    n = 512
    rate, lat, v, up = rng.uniform(0, 2, n), rng.uniform(-3, 3, n), rng.uniform(-0.3, 0.4, n), rng.uniform(-1, 1, n)
    got = run_traversal(np.stack([rate, lat, v, up, np.zeros(n), np.ones(n)], 1), speed_tolerance)[:, 0]
    V = np.exp(-np.abs(lat)) * np.exp(-np.minimum(v - 0.15, 0) ** 2 / speed_tolerance)
    expected = (np.clip(-0.05 * rate, -4, 4) + np.clip(-(1 - np.exp(-np.abs(lat))), -4, 4) + np.clip(8 * V, -8, 8)
                + np.clip(32 * V * (1 - np.tanh(rate / 0.2)), -32, 32) + np.where(up < 0, -16.0, 0.0))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)
    assert planetary_traversal.REWARD_NORMALISER == 40.0  # SRB's max(best 8 + 32, |worst| 4 + 4 + 16)


def test_a_tight_speed_tolerance_stops_paying_a_parked_rover():
    """On the line with a steady action: SRB's tolerance pays a parked rover 0.64 of the per-step
    maximum, 0.01 pays it 0.11, and both pay a rover at the target speed the maximum."""
    parked_and_driving = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 0.15, 1.0, 0.0, 1.0]])
    srb = run_traversal(parked_and_driving, 0.05)[:, 0] / planetary_traversal.REWARD_NORMALISER
    tight = run_traversal(parked_and_driving, 0.01)[:, 0] / planetary_traversal.REWARD_NORMALISER
    np.testing.assert_allclose(srb, [np.exp(-0.15 ** 2 / 0.05), 1.0], atol=1e-5)
    np.testing.assert_allclose(tight, [np.exp(-0.15 ** 2 / 0.01), 1.0], atol=1e-5)


def test_traversal_progress_on_hand_made_states():
    """Columns: along-line distance [m], lateral offset [m], elapsed time [s]."""
    states = np.array([
        [0.0, 0.0, 60.0],     # parked on the line
        [9.0, 0.0, 60.0],     # at 0.15 m/s on the line
        [12.0, 0.0, 60.0],    # faster: capped at 1
        [4.5, 0.0, 60.0],     # half the target speed
        [9.0, 1.0, 60.0],     # at speed, 1 m beside the line
        [-3.0, 0.0, 60.0],    # backwards
    ])
    x = np.zeros((len(states), 6))
    x[:, 4], x[:, 1], x[:, 5] = states[:, 0], states[:, 1], states[:, 2]
    progress = run_traversal(x)[:, 1]
    np.testing.assert_allclose(progress, [0.0, 1.0, 1.0, 0.5, np.exp(-1.0), 0.0], atol=1e-5)


@wp.kernel
def _attitude_kernel(base: wp.array[wp.quat], axes: wp.array[wp.vec3], angles: wp.array[float],
                     out: wp.array2d[float]):
    i = wp.tid()
    target = base[i] * wp.quat_from_axis_angle(wp.normalize(axes[i]), angles[i])
    out[i, 0] = orbital_navigation.attitude_precision(base[i], target, 0.5)
    out[i, 1] = orbital_navigation.attitude_precision(base[i], -target, 0.5)  # the same rotation


def test_attitude_precision_is_a_gaussian_of_the_rotation_angle():
    rng = np.random.default_rng(1)
    n = 256
    base = rng.normal(size=(n, 4))
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    angles = rng.uniform(0.0, np.pi, n)
    out = wp.zeros((n, 2), dtype=float, device="cpu")
    wp.launch(_attitude_kernel, dim=n, device="cpu", outputs=[out], inputs=[
        wp.array(base, dtype=wp.quat, device="cpu"), wp.array(rng.normal(size=(n, 3)), dtype=wp.vec3, device="cpu"),
        wp.array(angles, dtype=float, device="cpu")])
    expected = np.exp(-angles**2 / (2 * 0.5**2))
    np.testing.assert_allclose(out.numpy()[:, 0], expected, atol=2e-3)
    np.testing.assert_allclose(out.numpy()[:, 1], expected, atol=2e-3)
