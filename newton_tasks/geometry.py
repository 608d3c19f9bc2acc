"""Rotation helpers shared by task kernels (quaternions are xyzw, Warp's convention)."""

from __future__ import annotations

import warp as wp

vec6 = wp.types.vector(length=6, dtype=float)


@wp.func
def rot6d(q: wp.quat):
    """First two columns of the rotation matrix of ``q``, flattened column by column."""
    c0 = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    c1 = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))
    return vec6(c0[0], c0[1], c0[2], c1[0], c1[1], c1[2])


@wp.func
def quat_between(a: wp.vec3, b: wp.vec3):
    """Shortest-arc rotation taking unit vector ``a`` to unit vector ``b``."""
    d = wp.dot(a, b)
    if d < -0.999999:  # opposite: half turn about any axis orthogonal to a
        axis = wp.cross(wp.vec3(0.0, 0.0, 1.0), a)
        if wp.length(axis) < 1.0e-6:
            axis = wp.cross(wp.vec3(0.0, 1.0, 0.0), a)
        return wp.quat_from_axis_angle(wp.normalize(axis), wp.pi)
    c = wp.cross(a, b)
    return wp.normalize(wp.quat(c[0], c[1], c[2], 1.0 + d))


@wp.func
def quat_from_rpy(roll: float, pitch: float, yaw: float):
    """Rotation by roll about x, then pitch about y, then yaw about z (extrinsic)."""
    qx = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), roll)
    qy = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), pitch)
    qz = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)
    return qz * qy * qx
