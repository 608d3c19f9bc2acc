"""A four-wheel rover with active gimbal suspension, built in code (SRB "Nifty", after JPL's ERNEST).

Chassis -> front and rear gimbal (suspension yaw, then roll) -> an axle carrying two steer -> wheel
chains. Twelve actuated joints, grouped in the action order of ``TASKS.md``: four wheel drives,
four steering joints, two suspension yaws, two suspension rolls. Wheels are spheres: one smooth
contact patch against the heightfield, which keeps MuJoCo-Warp stable and cheap at 25 Hz control.
"""

from __future__ import annotations

from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

WHEEL_NAMES = ("fl", "fr", "rl", "rr")
"""Wheel order: front-left, front-right, rear-left, rear-right."""

JOINT_NAMES = (
    *(f"wheel_{w}" for w in WHEEL_NAMES),
    *(f"steer_{w}" for w in WHEEL_NAMES),
    "suspension_yaw_front",
    "suspension_yaw_rear",
    "suspension_roll_front",
    "suspension_roll_rear",
)
"""The 12 actuated joints, in action order."""

NUM_JOINTS = len(JOINT_NAMES)
WHEEL_SLICE = slice(0, 4)
STEER_SLICE = slice(4, 8)
FRONT_RIGHT_WHEEL = JOINT_NAMES.index("wheel_fr")
FRONT_RIGHT_STEER = JOINT_NAMES.index("steer_fr")


@dataclass(frozen=True)
class DriveSpec:
    """One group of joint drives (SRB's Nifty actuator values: gains, effort, speed cap, armature, friction)."""

    kp: float
    kd: float
    effort: float
    max_speed: float
    """Velocity cap [rad/s]."""
    action_scale: float
    """Wheels: target speed = scale * a [rad/s]; others: target = q + scale * a [rad]."""
    limit: float | None
    """Symmetric position limit [rad], or None for a continuous joint."""
    armature: float
    """Reflected motor inertia [kg m^2]."""
    friction: float
    """Joint (Coulomb) friction [N m]."""


WHEEL_DRIVE = DriveSpec(kp=0.0, kd=80.0, effort=80.0, max_speed=np.pi / 2, action_scale=1.5708, limit=None,
                        armature=1.0, friction=2.0)
STEER_DRIVE = DriveSpec(kp=100.0, kd=50.0, effort=200.0, max_speed=np.pi / 6, action_scale=0.7854, limit=np.pi / 2,
                        armature=2.0, friction=0.5)
YAW_DRIVE = DriveSpec(kp=1250.0, kd=750.0, effort=200.0, max_speed=np.pi / 12, action_scale=0.5236, limit=np.pi / 6,
                      armature=100.0, friction=40.0)
ROLL_DRIVE = DriveSpec(kp=15000.0, kd=5000.0, effort=200.0, max_speed=np.pi / 12, action_scale=0.2618,
                       limit=np.pi / 12, armature=75.0, friction=60.0)

JOINT_DRIVES = (WHEEL_DRIVE,) * 4 + (STEER_DRIVE,) * 4 + (YAW_DRIVE,) * 2 + (ROLL_DRIVE,) * 2
"""Drive of each actuated joint, in action order."""


@dataclass(frozen=True)
class RoverGeometry:
    """Dimensions [m] and masses [kg] of the rover (TASKS.md proposal: ~15 kg in total)."""

    chassis_half: tuple[float, float, float] = (0.2, 0.15, 0.075)
    chassis_mass: float = 6.0
    axle_x: float = 0.25
    """Gimbal pivots at +-axle_x along the chassis."""
    pivot_z: float = -0.06
    """Gimbal pivots and steer joints, below the chassis centre."""
    track_half: float = 0.3
    """Steer joints at +-track_half across the axle."""
    wheel_drop: float = 0.04
    """Wheel centre below its steer joint."""
    wheel_radius: float = 0.17
    """At the 90 deg/s wheel cap: 0.267 m/s top speed, so the 0.15 m/s target is 56% of it, and steps
    and obstacles of the course (up to 0.12 m / 0.15 m) stay below one wheel radius."""
    gimbal_mass: float = 0.5
    axle_mass: float = 1.0
    steer_mass: float = 0.25
    wheel_mass: float = 1.25
    """Wheel with its hub motor: heavy wheels keep the centre of mass low (fewer rollovers)."""

    @property
    def ride_height(self) -> float:
        """Chassis centre above flat ground with every joint at zero."""
        return self.wheel_radius + self.wheel_drop - self.pivot_z


def _box_density(mass: float, hx: float, hy: float, hz: float) -> float:
    return mass / (8.0 * hx * hy * hz)


def add_rover(
    builder: newton.ModelBuilder,
    geometry: RoverGeometry = RoverGeometry(),
    *,
    base_height: float = 0.0,
    wheel_mu: float = 0.8,
) -> dict[str, int]:
    """Add one rover to ``builder``: free base, chassis at ride height above ``base_height``.

    Wheel drives are built as POSITION_VELOCITY actuators with zero stiffness so that a wheel can be
    locked at run time by raising its stiffness (MuJoCo fixes the actuator set at build time).
    Every joint gets its drive's armature and friction (SRB's values). Returns the builder's joint
    index of every actuated joint, by name.
    """
    g = geometry
    hx, hy, hz = g.chassis_half
    solid = newton.ModelBuilder.ShapeConfig(mu=wheel_mu, collision_group=-1)
    ghost = newton.ModelBuilder.ShapeConfig(collision_group=0, has_shape_collision=False)

    def ghost_box(body: int, mass: float, half: tuple[float, float, float]) -> None:
        cfg = ghost.copy()
        cfg.density = _box_density(mass, *half)
        builder.add_shape_box(body, hx=half[0], hy=half[1], hz=half[2], cfg=cfg)

    z0 = base_height + g.ride_height
    chassis = builder.add_link(xform=wp.transform((0.0, 0.0, z0), wp.quat_identity()), label="chassis")
    chassis_cfg = solid.copy()
    chassis_cfg.density = _box_density(g.chassis_mass, hx, hy, hz)
    builder.add_shape_box(chassis, hx=hx, hy=hy, hz=hz, cfg=chassis_cfg)
    joints = [builder.add_joint_free(chassis, label="root")]
    index: dict[str, int] = {}

    def revolute(parent: int, child: int, name: str, axis: tuple[float, float, float],
                 offset: tuple[float, float, float], drive: DriveSpec) -> None:
        limited = drive.limit is not None
        joints.append(
            builder.add_joint_revolute(
                parent,
                child,
                axis=axis,
                parent_xform=wp.transform(offset, wp.quat_identity()),
                target_ke=drive.kp,
                target_kd=drive.kd,
                effort_limit=drive.effort,
                limit_lower=-drive.limit if limited else None,
                limit_upper=drive.limit if limited else None,
                armature=drive.armature,
                friction=drive.friction,
                actuator_mode=newton.JointTargetMode.POSITION_VELOCITY,
                label=name,
            )
        )
        index[name] = joints[-1]

    wheel_cfg = solid.copy()
    wheel_cfg.density = g.wheel_mass / (4.0 / 3.0 * np.pi * g.wheel_radius**3)
    for end, sign in (("front", 1.0), ("rear", -1.0)):
        pivot = (sign * g.axle_x, 0.0, z0 + g.pivot_z)
        gimbal = builder.add_link(xform=wp.transform(pivot, wp.quat_identity()), label=f"gimbal_{end}")
        ghost_box(gimbal, g.gimbal_mass, (0.03, 0.03, 0.03))
        revolute(chassis, gimbal, f"suspension_yaw_{end}", (0, 0, 1), (sign * g.axle_x, 0.0, g.pivot_z), YAW_DRIVE)
        axle = builder.add_link(xform=wp.transform(pivot, wp.quat_identity()), label=f"axle_{end}")
        ghost_box(axle, g.axle_mass, (0.03, g.track_half, 0.02))
        revolute(gimbal, axle, f"suspension_roll_{end}", (1, 0, 0), (0.0, 0.0, 0.0), ROLL_DRIVE)
        for side, y in (("l", g.track_half), ("r", -g.track_half)):
            name = f"{end[0]}{side}"
            steer_pos = (pivot[0], y, pivot[2])
            steer = builder.add_link(xform=wp.transform(steer_pos, wp.quat_identity()), label=f"steer_link_{name}")
            ghost_box(steer, g.steer_mass, (0.02, 0.02, 0.02))
            revolute(axle, steer, f"steer_{name}", (0, 0, 1), (0.0, y, 0.0), STEER_DRIVE)
            wheel_pos = (pivot[0], y, pivot[2] - g.wheel_drop)
            wheel = builder.add_link(xform=wp.transform(wheel_pos, wp.quat_identity()), label=f"wheel_link_{name}")
            builder.add_shape_sphere(wheel, radius=g.wheel_radius, cfg=wheel_cfg)
            revolute(steer, wheel, f"wheel_{name}", (0, 1, 0), (0.0, 0.0, -g.wheel_drop), WHEEL_DRIVE)
    builder.add_articulation(joints, label="rover")
    return {name: index[name] for name in JOINT_NAMES}
