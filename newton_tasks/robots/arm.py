"""Franka-Panda-like 7-DOF arm with an electric screwdriver, built in code, and its nominal kinematics.

The arm uses the published Panda kinematics (modified Denavit-Hartenberg parameters, Craig's
convention) and joint limits; link masses follow ``franka_description``, inertias are diagonal
approximations (no downloaded assets). Gravity is meant to be off for the arm (the task sets the
model's gravity to zero), so link inertias only shape the dynamics, never a sag.

The screwdriver is its own body on a fixed *mount* joint at the flange (link 7 + 0.107 m along z,
yaw -45 deg). A bent tool is a rotation of that mount joint about the flange x-axis, which lives in
the physical model only; the kinematics here (``panda_tcp``, ``panda_jacobian``, the IK and TCP
kernels, ``NominalKinematics``) always use the unbent tool, as the robot's controller would. The bit
is a velocity-driven revolute joint about the tool axis (a 5 mm hex, up to 4 pi rad/s, 100 N m,
kd 5000); its tip, the tool centre point (TCP), is 0.075 m from the flange.

Differential IK: each control step, one damped least-squares step
``dq = J^T (J J^T + lambda^2 I)^-1 e`` toward a commanded TCP pose, all worlds in one kernel. The
drives are heavily overdamped (kd / kp = 0.2 s), so a joint moves at about ``(kp / kd) * offset``;
the step is scaled so that no joint's offset asks for more than its velocity limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

ARM_DOF = 7
"""Number of arm joints."""

# Modified DH (a_{i-1}, d_i, alpha_{i-1}) of joints 1..7, metres and radians (Franka documentation).
PANDA_DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
JOINT_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
JOINT_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
EFFORT_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
VELOCITY_LIMIT = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
DRIVE_KP = 4000.0
DRIVE_KD = 800.0
JOINT_ARMATURE = 0.1
"""Reflected rotor inertia per arm joint [kg m^2]; keeps the wrist's small links well conditioned."""
LINK_MASS = (2.74, 2.74, 2.38, 2.38, 2.74, 1.55, 0.54)
LINK_GYRATION_RADIUS = (0.08, 0.08, 0.07, 0.07, 0.07, 0.05, 0.04)
Q_INIT_DEG = (0.0, 0.0, 0.0, -90.0, 0.0, 90.0, 45.0)
"""Initial joint configuration of TASKS.md: the tool points straight down."""

FLANGE_OFFSET = 0.107
FLANGE_YAW = -math.pi / 4
TOOL_LENGTH = 0.075
"""Flange to tool centre point (the bit's tip) along the tool axis [m]."""
BIT_JOINT_OFFSET = 0.045
"""Flange to the bit's joint along the tool axis [m]."""
BIT_LENGTH = TOOL_LENGTH - BIT_JOINT_OFFSET
"""Bit joint to tip [m]: the bit is the last 30 mm of the tool."""
TOOL_MASS = 0.8
BIT_MASS = 0.02
BIT_SPEED_LIMIT = 4.0 * math.pi
BIT_EFFORT_LIMIT = 100.0
BIT_KD = 5000.0
BIT_ARMATURE = 0.01
"""Motor rotor inertia reflected through the screwdriver's gearbox [kg m^2]."""
BIT_ACROSS_FLATS = 0.005


@dataclass(frozen=True)
class ArmHandles:
    """Indices, within one world's template, of the bodies and joints the task needs."""

    link7: int
    tool: int
    bit: int
    arm_joints: tuple[int, ...]
    mount_joint: int
    bit_joint: int
    bit_shape: int


def dh_transform(a: float, d: float, alpha: float) -> wp.transform:
    """Parent-to-joint transform of one modified-DH row at zero joint angle: Rx(alpha) Tx(a) Tz(d)."""
    rot = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), alpha)
    return wp.transform(wp.quat_rotate(rot, wp.vec3(a, 0.0, d)), rot)


def mount_transform(bend: float = 0.0, axis: tuple[float, float, float] = (1.0, 0.0, 0.0)) -> wp.transform:
    """Link-7-to-tool transform: flange offset and yaw, then a bend of ``bend`` rad about ``axis`` (flange frame)."""
    yaw = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), FLANGE_YAW)
    bent = wp.quat_from_axis_angle(wp.normalize(wp.vec3(*axis)), bend)
    return wp.transform(wp.vec3(0.0, 0.0, FLANGE_OFFSET), yaw * bent)


def link7_to_tcp() -> wp.transform:
    """Nominal (unbent) link-7-to-TCP transform."""
    return wp.transform_multiply(mount_transform(0.0), wp.transform(wp.vec3(0.0, 0.0, TOOL_LENGTH), wp.quat_identity()))


def joint_transforms() -> list[wp.transform]:
    """The seven parent-to-joint transforms of the arm, from ``PANDA_DH``."""
    return [dh_transform(*row) for row in PANDA_DH]


def add_link_visual(builder: newton.ModelBuilder, link: int, end: wp.vec3,
                    cfg: newton.ModelBuilder.ShapeConfig) -> None:
    """A capsule from the link's joint to ``end`` (the next joint, in the link frame), or a sphere if they coincide."""
    length = float(wp.length(end))
    if length < 1.0e-3:
        builder.add_shape_sphere(link, radius=0.06, cfg=cfg)
        return
    rot = wp.quat_between_vectors(wp.vec3(0.0, 0.0, 1.0), wp.normalize(end))
    builder.add_shape_capsule(link, radius=0.05, half_height=0.5 * length, xform=wp.transform(0.5 * end, rot), cfg=cfg)


def add_arm(builder: newton.ModelBuilder, q_init: np.ndarray | None = None) -> ArmHandles:
    """Add the arm (fixed base at the origin) and the screwdriver to ``builder``.

    Shapes are visual only: the task computes tool contacts itself (see ``newton_tasks.screw_thread``).
    """
    q_init = np.radians(Q_INIT_DEG) if q_init is None else np.asarray(q_init, dtype=float)
    visual = newton.ModelBuilder.ShapeConfig(density=0.0, has_shape_collision=False, has_particle_collision=False)
    x_ps = joint_transforms()
    link_ends = [wp.transform_get_translation(x) for x in x_ps[1:]] + [wp.vec3(0.0, 0.0, FLANGE_OFFSET)]
    parent, joints, pose = -1, [], wp.transform_identity()
    for i, (x_p, end, mass, radius) in enumerate(zip(x_ps, link_ends, LINK_MASS, LINK_GYRATION_RADIUS)):
        pose = wp.transform_multiply(pose, x_p)
        inertia = wp.mat33(np.eye(3) * mass * radius**2)
        link = builder.add_link(xform=pose, mass=mass, inertia=inertia, label=f"panda_link{i + 1}")
        add_link_visual(builder, link, end, visual)
        joints.append(
            builder.add_joint_revolute(
                parent, link, parent_xform=x_p, axis=newton.Axis.Z,
                target_q=float(q_init[i]), target_ke=DRIVE_KP, target_kd=DRIVE_KD,
                limit_lower=float(JOINT_LOWER[i]), limit_upper=float(JOINT_UPPER[i]),
                effort_limit=float(EFFORT_LIMIT[i]), velocity_limit=float(VELOCITY_LIMIT[i]),
                armature=JOINT_ARMATURE, actuator_mode=newton.JointTargetMode.POSITION, label=f"panda_joint{i + 1}",
            )
        )
        parent = link
    link7 = parent
    tool_pose = wp.transform_multiply(pose, mount_transform(0.0))
    half = 0.5 * BIT_JOINT_OFFSET
    tool = builder.add_link(
        xform=tool_pose, com=wp.vec3(0.0, 0.0, half), mass=TOOL_MASS,
        inertia=wp.mat33(np.diag([2.0e-3, 2.0e-3, 4.0e-4])), label="screwdriver",
    )
    builder.add_shape_cylinder(tool, radius=0.025, half_height=half, cfg=visual,
                               xform=wp.transform((0.0, 0.0, half), wp.quat_identity()))
    mount = builder.add_joint_fixed(link7, tool, parent_xform=mount_transform(0.0), label="tool_mount")
    bit_x = wp.transform(wp.vec3(0.0, 0.0, BIT_JOINT_OFFSET), wp.quat_identity())
    bit = builder.add_link(
        xform=wp.transform_multiply(tool_pose, bit_x), com=wp.vec3(0.0, 0.0, 0.5 * BIT_LENGTH), mass=BIT_MASS,
        inertia=wp.mat33(np.diag([2.0e-6, 2.0e-6, 1.0e-7])), label="screwdriver_bit",
    )
    bit_shape = builder.add_shape_cylinder(
        bit, radius=0.5 * BIT_ACROSS_FLATS, half_height=0.5 * BIT_LENGTH,
        xform=wp.transform((0.0, 0.0, 0.5 * BIT_LENGTH), wp.quat_identity()), cfg=visual,
    )
    bit_joint = builder.add_joint_revolute(
        tool, bit, parent_xform=bit_x, axis=newton.Axis.Z, target_ke=0.0, target_kd=BIT_KD,
        effort_limit=BIT_EFFORT_LIMIT, velocity_limit=BIT_SPEED_LIMIT, armature=BIT_ARMATURE,
        actuator_mode=newton.JointTargetMode.VELOCITY, label="screwdriver_bit_joint",
    )
    builder.add_articulation([*joints, mount, bit_joint], label="panda")
    start = builder.joint_q_start[joints[0]]
    builder.joint_q[start : start + ARM_DOF] = [float(v) for v in q_init]
    return ArmHandles(link7, tool, bit, tuple(joints), mount, bit_joint, bit_shape)


@wp.func
def quat_to_rotvec(q: wp.quat) -> wp.vec3:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    v = wp.vec3(q[0], q[1], q[2])
    w = q[3]
    if w < 0.0:
        v = -v
        w = -w
    s = wp.length(v)
    if s < 1.0e-9:
        return 2.0 * v
    return v * (2.0 * wp.atan2(s, w) / s)


@wp.func
def rotvec_to_quat(r: wp.vec3) -> wp.quat:
    """Unit quaternion of a rotation vector."""
    angle = wp.length(r)
    if angle < 1.0e-9:
        return wp.quat_identity()
    return wp.quat_from_axis_angle(r / angle, angle)


@wp.func
def panda_tcp(
    joint_q: wp.array[float], q_offset: int, joint_x: wp.array[wp.transform], tcp_x: wp.transform
) -> wp.transform:
    """Nominal TCP pose in the base frame for the seven joint angles starting at ``joint_q[q_offset]``."""
    pose = wp.transform_identity()
    for i in range(7):
        rot = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), joint_q[q_offset + i])
        pose = pose * joint_x[i] * wp.transform(wp.vec3(0.0), rot)
    return pose * tcp_x


mat67 = wp.types.matrix(shape=(6, 7), dtype=float)
mat66 = wp.types.matrix(shape=(6, 6), dtype=float)
vec6 = wp.types.vector(length=6, dtype=float)
vec7 = wp.types.vector(length=7, dtype=float)


@wp.func
def panda_jacobian(
    joint_q: wp.array[float], q_offset: int, joint_x: wp.array[wp.transform], tcp_x: wp.transform
) -> mat67:
    """Nominal geometric Jacobian (linear rows 0-2, angular rows 3-5) of the TCP in the base frame.

    The first pass stores each joint's axis in the angular rows and its origin in the linear rows;
    the second replaces the origins by ``axis x (tcp - origin)``.
    """
    pose = wp.transform_identity()
    jac = mat67()
    for i in range(7):
        rot = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), joint_q[q_offset + i])
        pose = pose * joint_x[i] * wp.transform(wp.vec3(0.0), rot)
        z = wp.transform_vector(pose, wp.vec3(0.0, 0.0, 1.0))
        p = wp.transform_get_translation(pose)
        for r in range(3):
            jac[3 + r, i] = z[r]
            jac[r, i] = p[r]
    tcp = wp.transform_get_translation(pose * tcp_x)
    for i in range(7):
        z = wp.vec3(jac[3, i], jac[4, i], jac[5, i])
        lin = wp.cross(z, tcp - wp.vec3(jac[0, i], jac[1, i], jac[2, i]))
        for r in range(3):
            jac[r, i] = lin[r]
    return jac


@wp.func
def solve_spd6(a: mat66, b: vec6) -> vec6:
    """Solve ``a x = b`` for a symmetric positive-definite 6x6 ``a`` by Cholesky factorisation."""
    low = mat66()
    for j in range(6):
        diag = a[j, j]
        for k in range(j):
            diag -= low[j, k] * low[j, k]
        low[j, j] = wp.sqrt(wp.max(diag, 1.0e-12))
        for i in range(j + 1, 6):
            off = a[i, j]
            for k in range(j):
                off -= low[i, k] * low[j, k]
            low[i, j] = off / low[j, j]
    y = vec6()
    for i in range(6):
        acc = b[i]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    x = vec6()
    for ii in range(6):
        i = 5 - ii
        acc = y[i]
        for k in range(i + 1, 6):
            acc -= low[k, i] * x[k]
        x[i] = acc / low[i, i]
    return x


@wp.kernel
def relative_pose_ik_kernel(
    actions: wp.array2d[float],
    action_scale: float,
    joint_q: wp.array[float],
    coord_stride: int,
    joint_x: wp.array[wp.transform],
    tcp_x: wp.transform,
    q_lower: wp.array[float],
    q_upper: wp.array[float],
    max_offset: wp.array[float],
    damping: float,
    leash_pos: float,
    leash_rot: float,
    command: wp.array[wp.transform],
    target_q: wp.array[float],
):
    """Move each world's commanded TCP pose by the scaled relative action, then one damped least-squares IK step.

    ``actions[w, 0:3]`` is a base-frame translation and ``actions[w, 3:6]`` a base-frame rotation vector,
    both times ``action_scale``. The command is kept within ``leash_pos`` / ``leash_rot`` of the nominal
    TCP so that it cannot wind up against an obstacle. The joint step ``J^T (J J^T + damping^2 I)^-1 e`` is
    scaled down uniformly so that no joint's offset exceeds ``max_offset`` (its velocity limit for the
    drive), and the target is clamped to the joint limits. Writes ``command[w]`` and the arm rows of ``target_q``.
    """
    w = wp.tid()
    offset = w * coord_stride
    tcp = panda_tcp(joint_q, offset, joint_x, tcp_x)
    p_tcp = wp.transform_get_translation(tcp)
    r_tcp = wp.transform_get_rotation(tcp)
    cmd = command[w]
    dp = wp.vec3(actions[w, 0], actions[w, 1], actions[w, 2]) * action_scale
    dr = wp.vec3(actions[w, 3], actions[w, 4], actions[w, 5]) * action_scale
    e_p = wp.transform_get_translation(cmd) + dp - p_tcp
    if wp.length(e_p) > leash_pos:
        e_p = e_p * (leash_pos / wp.length(e_p))
    e_r = quat_to_rotvec(rotvec_to_quat(dr) * wp.transform_get_rotation(cmd) * wp.quat_inverse(r_tcp))
    if wp.length(e_r) > leash_rot:
        e_r = e_r * (leash_rot / wp.length(e_r))
    command[w] = wp.transform(p_tcp + e_p, wp.normalize(rotvec_to_quat(e_r) * r_tcp))
    jac = panda_jacobian(joint_q, offset, joint_x, tcp_x)
    jjt = jac @ wp.transpose(jac)
    for i in range(6):
        jjt[i, i] += damping * damping
    err = vec6(e_p[0], e_p[1], e_p[2], e_r[0], e_r[1], e_r[2])
    dq = wp.transpose(jac) @ solve_spd6(jjt, err)
    ratio = float(1.0)
    for j in range(7):
        ratio = wp.max(ratio, wp.abs(dq[j]) / max_offset[j])
    for j in range(7):
        target_q[offset + j] = wp.clamp(joint_q[offset + j] + dq[j] / ratio, q_lower[j], q_upper[j])


class NominalKinematics:
    """Device arrays of the unbent Panda + screwdriver kinematics that the kernels above consume."""

    def __init__(self, device: wp.context.Devicelike = None):
        self.joint_x = wp.array(joint_transforms(), dtype=wp.transform, device=device)
        self.tcp_x = link7_to_tcp()
        self.q_lower = wp.array(JOINT_LOWER, dtype=float, device=device)
        self.q_upper = wp.array(JOINT_UPPER, dtype=float, device=device)
        # The overdamped drive moves at (kp / kd) * offset: cap the offset at the velocity limit.
        self.max_offset = wp.array(VELOCITY_LIMIT * DRIVE_KD / DRIVE_KP, dtype=float, device=device)
