"""A free-flying spacecraft: one rigid cube with 12 body-frame thrusters (TASKS.md section 2).

Thrusters come in co-located triples at four corners of the cube (layout of the Space Robotics
Bench); thruster ``i`` with command ``a_i`` in [0, 1] pushes the body with ``-thrust * a_i * exhaust_i``
at its position, so its torque about the centre of mass is ``(position_i - com) x F_i``.
"""

from __future__ import annotations

import newton
import numpy as np
import warp as wp

SIDE = 0.3
"""Edge of the cube, metres."""
DENSITY = 1500.0
"""kg/m^3: 40.5 kg, inertia 0.6075 kg m^2 about each axis."""
THRUST = 10.0
"""Newtons per thruster at full command."""

_CORNERS = np.array([(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)], dtype=np.float32) * (SIDE / 2)
THRUSTER_POSITIONS = np.repeat(_CORNERS, 3, axis=0)
"""(12, 3) body-frame thruster positions: thrusters 0-2, 3-5, 6-8, 9-11 share a corner."""
THRUSTER_EXHAUSTS = np.array([
    (1, 0, 0), (0, 1, 0), (0, 0, 1),
    (1, 0, 0), (0, -1, 0), (0, 0, -1),
    (-1, 0, 0), (0, 1, 0), (0, 0, -1),
    (-1, 0, 0), (0, -1, 0), (0, 0, 1),
], dtype=np.float32)
"""(12, 3) body-frame exhaust directions; the force on the body points the other way."""
NUM_THRUSTERS = 12


def add_spacecraft(builder: newton.ModelBuilder, label: str = "spacecraft") -> int:
    """Add the spacecraft body (no joint: a free rigid body integrated in maximal coordinates).

    Returns:
        The body index within ``builder``.
    """
    body = builder.add_link(label=label)
    cfg = newton.ModelBuilder.ShapeConfig(density=DENSITY, has_shape_collision=False)
    builder.add_shape_box(body, hx=SIDE / 2, hy=SIDE / 2, hz=SIDE / 2, cfg=cfg, color=(0.8, 0.7, 0.3),
                          label=f"{label}_hull")
    return body


def add_target_marker(builder: newton.ModelBuilder, label: str = "target") -> int:
    """Add a massless kinematic marker (a sphere with a +x pointer) that shows the target pose in renders.

    Returns:
        The body index within ``builder``.
    """
    body = builder.add_link(label=label, is_kinematic=True)
    cfg = newton.ModelBuilder.ShapeConfig(density=0.0, has_shape_collision=False)
    builder.add_shape_sphere(body, radius=0.06, cfg=cfg, color=(0.9, 0.3, 0.1), label=f"{label}_sphere")
    builder.add_shape_box(body, xform=wp.transform((0.12, 0.0, 0.0), wp.quat_identity()), hx=0.12, hy=0.015,
                          hz=0.015, cfg=cfg, color=(0.9, 0.3, 0.1), label=f"{label}_pointer")
    return body


@wp.kernel
def thruster_wrench_kernel(
    actions: wp.array2d[float],
    health: wp.array2d[float],
    positions: wp.array[wp.vec3],
    exhausts: wp.array[wp.vec3],
    thrust: float,
    root_body: wp.array[wp.int32],
    body_com: wp.array[wp.vec3],
    wrench: wp.array[wp.spatial_vector],
):
    """Body-frame thrust force and torque about the COM per world (health 0 = failed thruster)."""
    w = wp.tid()
    com = body_com[root_body[w]]
    force = wp.vec3()
    torque = wp.vec3()
    for i in range(actions.shape[1]):
        f = exhausts[i] * (-thrust * wp.clamp(actions[w, i], 0.0, 1.0) * health[w, i])
        force += f
        torque += wp.cross(positions[i] - com, f)
    wrench[w] = wp.spatial_vector(force, torque)


@wp.kernel
def apply_body_wrench_kernel(
    root_body: wp.array[wp.int32],
    body_q: wp.array[wp.transform],
    thrust_wrench: wp.array[wp.spatial_vector],
    disturbance: wp.array[wp.spatial_vector],
    body_f: wp.array[wp.spatial_vector],
):
    """``body_f`` of the root body = its body-frame thrust plus a body-frame disturbance, rotated to the world.

    The disturbance wrench is given in the body frame, as SRB's ``apply_external_force_torque`` applies it.
    """
    w = wp.tid()
    b = root_body[w]
    rot = wp.transform_get_rotation(body_q[b])
    local = thrust_wrench[w] + disturbance[w]
    body_f[b] = wp.spatial_vector(wp.quat_rotate(rot, wp.spatial_top(local)),
                                  wp.quat_rotate(rot, wp.spatial_bottom(local)))
