"""Per-world domain randomisation, resampled at reset, every term switchable.

Physical terms (gravity, masses and inertias, centres of mass, friction) are written into the
model arrays of the worlds being reset, from a snapshot of the nominal values taken at start-up,
so a term that is off (``None``) restores the nominal value. Event terms (pushes and persistent
wrenches) fire at random intervals and are exposed as one world-frame wrench per world
(``DomainRandomizer.wrench``) that the task adds to its root body every physics substep.
Everything runs as Warp kernels over all worlds and can be captured in a graph.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

from .validation import check_int, check_interval, check_real, check_vector

Interval = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Randomization:
    """Which randomisation terms are on, and their ranges (``None`` switches a term off).

    Every range is checked when made: finite, ``lo <= hi`` and physically valid (limits below);
    a bad one raises naming the term and its value.

    Attributes:
        gravity_scale: factor on the nominal gravity magnitude, ``U(lo, hi)``, ``0 <= lo``.
        gravity_tilt_deg: largest tilt of the gravity direction, degrees, in ``[0, 180]``.
        mass_scale: factor on each body's mass and inertia, ``U(lo, hi)``, ``0 < lo``.
        com_shift: largest shift of each body's centre of mass per axis, metres, ``>= 0``.
        friction: friction coefficient of the robot's shapes, ``U(lo, hi)``, ``0 <= lo``.
        push_interval: seconds between pushes, ``U(lo, hi)``, ``0 < lo``; a push changes the root
            body's velocity by up to ``push_linear`` (m/s) and ``push_angular`` (rad/s) per axis (``>= 0``).
        wrench_interval: seconds between changes of a persistent world-frame wrench on the root
            body, ``0 < lo``, of up to ``wrench_force`` (N) and ``wrench_torque`` (N m) per axis (``>= 0``).
    """

    gravity_scale: Interval | None = (0.9, 1.1)
    gravity_tilt_deg: float | None = 5.0
    mass_scale: Interval | None = (0.8, 1.2)
    com_shift: float | None = 0.01
    friction: Interval | None = (0.4, 1.0)
    push_interval: Interval | None = None
    push_linear: Vec3 = (0.0, 0.0, 0.0)
    push_angular: Vec3 = (0.0, 0.0, 0.0)
    wrench_interval: Interval | None = None
    wrench_force: Vec3 = (0.0, 0.0, 0.0)
    wrench_torque: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        checked = {}
        for name, low, low_open in (("gravity_scale", 0.0, False), ("mass_scale", 0.0, True), ("friction", 0.0, False),
                                    ("push_interval", 0.0, True), ("wrench_interval", 0.0, True)):
            if getattr(self, name) is not None:
                checked[name] = check_interval(f"Randomization.{name}", getattr(self, name), low, low_open)
        if self.gravity_tilt_deg is not None:
            checked["gravity_tilt_deg"] = check_real("Randomization.gravity_tilt_deg", self.gravity_tilt_deg,
                                                     low=0.0, high=180.0)
        if self.com_shift is not None:
            checked["com_shift"] = check_real("Randomization.com_shift", self.com_shift, low=0.0)
        for name in ("push_linear", "push_angular", "wrench_force", "wrench_torque"):
            checked[name] = check_vector(f"Randomization.{name}", getattr(self, name), 3, low=0.0)
        for name, value in checked.items():  # plain floats and tuples, so that the config hashes and compares
            object.__setattr__(self, name, value)

    @classmethod
    def off(cls) -> Randomization:
        """Nominal physics: every term off."""
        return cls(gravity_scale=None, gravity_tilt_deg=None, mass_scale=None, com_shift=None, friction=None)

    def replace(self, **changes) -> Randomization:
        """A copy with some terms changed; unknown term names raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown randomisation terms {unknown}; known: {sorted(known)}")
        return dataclasses.replace(self, **changes)

    @property
    def model_flags(self) -> int:
        """``newton.ModelFlags`` of the model arrays that resampling writes."""
        flags = newton.ModelFlags.MODEL_PROPERTIES | newton.ModelFlags.BODY_INERTIAL_PROPERTIES
        return int(flags | newton.ModelFlags.SHAPE_PROPERTIES)


def resolve_randomization(randomize: bool | Randomization | dict, default: Randomization) -> Randomization:
    """Turn ``make_vec_env``'s ``randomize`` argument into a :class:`Randomization`.

    ``True`` gives the task's default, ``False`` nominal physics, a dict changes terms of the default.
    """
    if isinstance(randomize, Randomization):
        return randomize
    if isinstance(randomize, dict):
        return default.replace(**randomize)
    if randomize is True:
        return default
    if randomize is False:
        return Randomization.off()
    raise TypeError(f"randomize must be a bool, a dict of terms or a Randomization, got {type(randomize).__name__}")


def check_seed(seed: int, name: str = "seed") -> int:
    """``seed`` as an ``int`` in ``[0, 2**32)``, the range of the per-world random streams."""
    return check_int(name, seed, low=0, high=2**32 - 1)


def seed_rng(num_worlds: int, seed: int, device) -> wp.array:
    """One independent uint32 random stream per world (``wp.randf`` advances it in place)."""
    worlds = np.arange(num_worlds, dtype=np.uint64)
    states = _pcg(_pcg(np.uint64(seed & 0xFFFFFFFF)) + worlds)
    return wp.array(states.astype(np.uint32), dtype=wp.uint32, device=device)


def _pcg(x: np.ndarray) -> np.ndarray:
    """The PCG hash, on uint64 arrays holding 32-bit values."""
    mask = np.uint64(0xFFFFFFFF)
    x = (np.asarray(x, dtype=np.uint64) * np.uint64(747796405) + np.uint64(2891336453)) & mask
    word = (((x >> ((x >> np.uint64(28)) + np.uint64(4))) ^ x) * np.uint64(277803737)) & mask
    return ((word >> np.uint64(22)) ^ word) & mask


@wp.func
def symmetric_vec3(half: wp.vec3, r0: float, r1: float, r2: float):
    """Map three ``U(0, 1)`` draws to a vector with components in ``U(-half_i, half_i)``."""
    return wp.vec3(half[0] * (2.0 * r0 - 1.0), half[1] * (2.0 * r1 - 1.0), half[2] * (2.0 * r2 - 1.0))


# Kernels draw with ``wp.randf(s)`` inline: it advances the local stream ``s`` in place, which a
# ``wp.func`` argument (passed by value) would not.


@wp.kernel
def _resample_physics_kernel(
    mask: wp.array[wp.bool],
    rng: wp.array[wp.uint32],
    body_world_start: wp.array[wp.int32],
    shape_world_start: wp.array[wp.int32],
    gravity_on: int, gravity_scale: wp.vec2, gravity_tilt: float,
    mass_on: int, mass_scale: wp.vec2,
    com_on: int, com_shift: float,
    friction_on: int, friction: wp.vec2,
    nominal_gravity: wp.array[wp.vec3],
    nominal_mass: wp.array[float],
    nominal_inertia: wp.array[wp.mat33],
    nominal_com: wp.array[wp.vec3],
    nominal_mu: wp.array[float],
    gravity: wp.array[wp.vec3],
    body_mass: wp.array[float], body_inv_mass: wp.array[float],
    body_inertia: wp.array[wp.mat33], body_inv_inertia: wp.array[wp.mat33],
    body_com: wp.array[wp.vec3],
    shape_mu: wp.array[float],
):
    w = wp.tid()
    if not mask[w]:
        return
    s = rng[w]
    g = nominal_gravity[w]
    if gravity_on != 0:
        scale = wp.lerp(gravity_scale[0], gravity_scale[1], wp.randf(s))
        # tilt about a random horizontal axis, uniform in angle up to gravity_tilt
        heading = wp.lerp(0.0, 2.0 * wp.pi, wp.randf(s))
        tilt = wp.lerp(0.0, gravity_tilt, wp.randf(s))
        axis = wp.vec3(wp.cos(heading), wp.sin(heading), 0.0)
        g = wp.quat_rotate(wp.quat_from_axis_angle(axis, tilt), g) * scale
    gravity[w] = g
    for b in range(body_world_start[w], body_world_start[w + 1]):
        k = 1.0
        if mass_on != 0:
            k = wp.lerp(mass_scale[0], mass_scale[1], wp.randf(s))
        m = nominal_mass[b] * k
        inertia = nominal_inertia[b] * k
        body_mass[b] = m
        body_inertia[b] = inertia
        if m > 0.0:
            body_inv_mass[b] = 1.0 / m
            body_inv_inertia[b] = wp.inverse(inertia)
        c = nominal_com[b]
        if com_on != 0:
            c = c + symmetric_vec3(wp.vec3(com_shift), wp.randf(s), wp.randf(s), wp.randf(s))
        body_com[b] = c
    for i in range(shape_world_start[w], shape_world_start[w + 1]):
        mu = nominal_mu[i]
        if friction_on != 0:
            mu = wp.lerp(friction[0], friction[1], wp.randf(s))
        shape_mu[i] = mu
    rng[w] = s


@wp.kernel
def _reset_events_kernel(
    mask: wp.array[wp.bool], rng: wp.array[wp.uint32],
    push_interval: wp.vec2, wrench_interval: wp.vec2,
    push_timer: wp.array[float], wrench_timer: wp.array[float],
    wrench: wp.array[wp.spatial_vector], persistent: wp.array[wp.spatial_vector],
):
    w = wp.tid()
    if not mask[w]:
        return
    s = rng[w]
    push_timer[w] = wp.lerp(push_interval[0], push_interval[1], wp.randf(s))
    wrench_timer[w] = wp.lerp(wrench_interval[0], wrench_interval[1], wp.randf(s))
    persistent[w] = wp.spatial_vector()
    wrench[w] = wp.spatial_vector()
    rng[w] = s


@wp.kernel
def _events_kernel(
    rng: wp.array[wp.uint32],
    control_dt: float,
    root_body: wp.array[wp.int32],
    body_q: wp.array[wp.transform], body_mass: wp.array[float], body_inertia: wp.array[wp.mat33],
    push_on: int, push_interval: wp.vec2, push_linear: wp.vec3, push_angular: wp.vec3,
    wrench_on: int, wrench_interval: wp.vec2, wrench_force: wp.vec3, wrench_torque: wp.vec3,
    push_timer: wp.array[float], wrench_timer: wp.array[float],
    persistent: wp.array[wp.spatial_vector],
    wrench: wp.array[wp.spatial_vector],
):
    w = wp.tid()
    s = rng[w]
    if wrench_on != 0:
        wrench_timer[w] = wrench_timer[w] - control_dt
        if wrench_timer[w] <= 0.0:
            wrench_timer[w] = wp.lerp(wrench_interval[0], wrench_interval[1], wp.randf(s))
            force = symmetric_vec3(wrench_force, wp.randf(s), wp.randf(s), wp.randf(s))
            torque = symmetric_vec3(wrench_torque, wp.randf(s), wp.randf(s), wp.randf(s))
            persistent[w] = wp.spatial_vector(force, torque)
    total = persistent[w]
    if push_on != 0:
        push_timer[w] = push_timer[w] - control_dt
        if push_timer[w] <= 0.0:
            push_timer[w] = wp.lerp(push_interval[0], push_interval[1], wp.randf(s))
            # a velocity change spread over this control step: F = m dv / dt, tau = R I R^T dw / dt
            b = root_body[w]
            rot = wp.transform_get_rotation(body_q[b])
            dv = symmetric_vec3(push_linear, wp.randf(s), wp.randf(s), wp.randf(s))
            dw = symmetric_vec3(push_angular, wp.randf(s), wp.randf(s), wp.randf(s))
            torque = wp.quat_rotate(rot, body_inertia[b] * wp.quat_rotate_inv(rot, dw))
            total = total + wp.spatial_vector(dv * body_mass[b], torque) / control_dt
    wrench[w] = total
    rng[w] = s


class DomainRandomizer:
    """Applies a :class:`Randomization` to the worlds of a finalised model.

    Args:
        model: the finalised model (its body and shape arrays are edited in place).
        config: which terms are on.
        rng: one random stream per world (shared with the task, advanced in place).
        control_dt: seconds per control step (event timers count down by it).
        root_body: per world, the global index of the body that pushes and wrenches act on.
    """

    def __init__(self, model: newton.Model, config: Randomization, rng: wp.array, control_dt: float,
                 root_body: wp.array):
        self.model = model
        self.config = config
        self.rng = rng
        self.control_dt = control_dt
        self.root_body = root_body
        self.num_worlds = model.world_count
        device = model.device
        self.nominal_gravity = wp.clone(model.gravity)
        self.nominal_mass = wp.clone(model.body_mass)
        self.nominal_inertia = wp.clone(model.body_inertia)
        self.nominal_com = wp.clone(model.body_com)
        self.nominal_mu = wp.clone(model.shape_material_mu)
        self.push_timer = wp.zeros(self.num_worlds, dtype=float, device=device)
        self.wrench_timer = wp.zeros(self.num_worlds, dtype=float, device=device)
        self.persistent = wp.zeros(self.num_worlds, dtype=wp.spatial_vector, device=device)
        self.wrench = wp.zeros(self.num_worlds, dtype=wp.spatial_vector, device=device)
        """World-frame wrench (force, torque) at the root body's COM, per world: add it every substep."""

    @property
    def events_on(self) -> bool:
        """Whether pushes or wrenches are switched on."""
        return self.config.push_interval is not None or self.config.wrench_interval is not None

    def resample(self, mask: wp.array) -> None:
        """Draw new physical parameters (or restore nominal ones) and restart event timers in masked worlds."""
        c = self.config
        m = self.model
        wp.launch(_resample_physics_kernel, dim=self.num_worlds, device=m.device, inputs=[
            mask, self.rng, m.body_world_start, m.shape_world_start,
            int(c.gravity_scale is not None or c.gravity_tilt_deg is not None),
            wp.vec2(*(c.gravity_scale or (1.0, 1.0))), math.radians(c.gravity_tilt_deg or 0.0),
            int(c.mass_scale is not None), wp.vec2(*(c.mass_scale or (1.0, 1.0))),
            int(c.com_shift is not None), float(c.com_shift or 0.0),
            int(c.friction is not None), wp.vec2(*(c.friction or (0.0, 0.0))),
            self.nominal_gravity, self.nominal_mass, self.nominal_inertia, self.nominal_com, self.nominal_mu,
            m.gravity, m.body_mass, m.body_inv_mass, m.body_inertia, m.body_inv_inertia, m.body_com,
            m.shape_material_mu,
        ])
        wp.launch(_reset_events_kernel, dim=self.num_worlds, device=m.device, inputs=[
            mask, self.rng, wp.vec2(*(c.push_interval or (0.0, 0.0))), wp.vec2(*(c.wrench_interval or (0.0, 0.0))),
            self.push_timer, self.wrench_timer, self.wrench, self.persistent,
        ])

    def step(self, state: newton.State) -> None:
        """Advance event timers by one control step and update :attr:`wrench` (call once per control step)."""
        if not self.events_on:
            return
        c = self.config
        m = self.model
        wp.launch(_events_kernel, dim=self.num_worlds, device=m.device, inputs=[
            self.rng, self.control_dt, self.root_body, state.body_q, m.body_mass, m.body_inertia,
            int(c.push_interval is not None), wp.vec2(*(c.push_interval or (1.0, 1.0))),
            wp.vec3(*c.push_linear), wp.vec3(*c.push_angular),
            int(c.wrench_interval is not None), wp.vec2(*(c.wrench_interval or (1.0, 1.0))),
            wp.vec3(*c.wrench_force), wp.vec3(*c.wrench_torque),
            self.push_timer, self.wrench_timer, self.persistent, self.wrench,
        ])
