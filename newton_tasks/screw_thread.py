"""M8 bolt in a fixed nut, driven by the screwdriver bit through a compliant socket engagement.

Newton's SDF and hydroelastic mesh contacts need CUDA, and a meshed thread at 0.1 mm clearance would
need far smaller time steps than the task's 2 ms, so the bolt is a reduced model that runs the same
on CPU and GPU: one Warp kernel per physics substep, over all worlds.

Bolt (one helical degree of freedom). The bolt stays upright on the nut's axis; its state is the
screwing angle ``s`` (tightening positive, i.e. clockwise seen from above for the right-handed
thread), with axial travel ``pitch * s / (2 pi)`` downward. ``s`` runs from 0 (three pitches above
seated) to ``2 pi * turns`` (seated), where a hard stop holds it. The 0.1 kg bolt's ~1e-6 kg m^2
of inertia is negligible next to its thread friction, so it is quasi-static: it turns with the bit
while the engagement can carry the thread's friction torque, and stands still otherwise.

Bit tip and socket (penalty contacts on the tool's real pose). The bit's tip is a point at the
TCP of the *physical* model (read from the bit body's pose in the Newton state, so a bent tool is
seen here and nowhere else), with the bit's axis as its direction. Against the bolt it meets:
  * the hex socket (5.2 mm across flats, 3.95 mm deep) when it enters within the socket's mouth
    (the 0.1 mm bit clearance plus a 2 mm lead-in) tilted less than the entry tilt: the socket
    floor pushes it back axially, and the walls centre it laterally along a 45 deg lead-in cone
    (the wall radius shrinks from the mouth to the clearance over the first ``lead_in`` of depth:
    a chamfered socket or a tapered bit, which a point tip stands for); once inside it stays
    inside (``in_socket``) until it rises out, so the walls hold it however hard it is pushed;
  * otherwise the head's top face (13 mm head), or its side when that is the shallower penetration;
  * outside the head, the fixture plate that holds the nut (the "robot contact" of the rewards).
Forces are springs (1e5 N/m) with damping on the tip's velocity, applied to the bit body in
``body_f`` (force at the tip, as a wrench about the bit's centre of mass).

Torque transfer. The engagement ``e`` in [0, 1] is the product of a lateral factor (1 within the
0.1 mm clearance, falling smoothly to 0 at the mouth's edge), a tilt factor (1 below 5 deg, falling
to 0 at 8 deg: a ball-end hex bit's allowance, where a straight bit in 0.1 mm of clearance takes
~3 deg) and an insertion factor (rising
from 0 to 1 over the first millimetre of insertion). The socket can carry ``e * grip_torque``. The
bolt turns with the bit's rotation about the socket axis (the bit joint plus any rotation of the arm)
when that capacity exceeds the thread friction ``running_torque * friction + thread_mu * 0.58 * d2 * F``
(F the axial push); the bit then feels the friction torque. When the bolt is seated (or at the start
stop, turning backwards) or the capacity is too small, the bit slips in the socket and feels the
capacity instead. Both reactions use ``tanh(omega / slip_speed)`` as a smooth sign.

Limits of the model: no hex phase (the bit is assumed to find the flats while it spins, as a real
screwdriver does within a fraction of a turn); the tip is a point, so the bit's own radius does not
collide with the socket wall or the head's edge, and nothing else of the arm or tool collides;
contacts are frictionless; bending and elastic wind-up of the bit are not simulated; the bolt
cannot wobble, so its tilt is always zero; backing out past the start is a stop.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import warp as wp


@dataclass(frozen=True)
class ScrewSpec:
    """Geometry and contact constants of the bolt, socket and fixture (SI units)."""

    pitch: float = 1.25e-3
    turns: float = 3.0
    """Turns from the start to seated."""
    head_height: float = 5.3e-3
    head_radius: float = 6.5e-3
    """Inscribed radius of the 13 mm head."""
    socket_depth: float = 3.95e-3
    clearance: float = 0.1e-3
    """Radial clearance of the 5.0 mm bit in the 5.2 mm socket."""
    lead_in: float = 2.0e-3
    """Radial width (and depth) of the 45 deg lead-in beyond the clearance: a tip that lands within
    ``clearance + lead_in`` of the axis (inside the 2.6 mm half-width of the socket) slides in."""
    tilt_clearance: float = math.radians(5.0)
    """Tilt of the bit from the socket's axis up to which it grips fully (a ball-end bit)."""
    tilt_falloff: float = math.radians(3.0)
    """Further tilt over which the grip falls to zero; past both the bit cannot enter."""
    engage_depth: float = 1.0e-3
    """Insertion at which the bit grips fully."""
    grip_torque: float = 8.0
    """Torque the fully engaged socket carries before the bit slips (a screwdriver clutch)."""
    running_torque: float = 0.3
    """Thread friction torque at friction coefficient 1 and no axial load [N m]."""
    thread_mu: float = 0.15
    thread_d2: float = 7.19e-3
    """Pitch diameter of M8 x 1.25."""
    slip_speed: float = 1.0
    """Angular speed of the smooth sign of friction and slip torques [rad/s]."""
    contact_stiffness: float = 1.0e5
    contact_damping: float = 100.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ScrewSpec.{f.name} must be a positive finite number, got {value!r}")

    @property
    def travel(self) -> float:
        """Axial distance from the start to seated [m]."""
        return self.pitch * self.turns

    @property
    def max_angle(self) -> float:
        """Screwing angle at which the bolt is seated [rad]."""
        return 2.0 * math.pi * self.turns

    def params(self) -> ScrewParams:
        """The constants as the struct that ``screw_substep_kernel`` takes."""
        p = ScrewParams()
        for field in dataclasses.fields(self):
            if field.name != "turns":
                setattr(p, field.name, getattr(self, field.name))
        p.max_angle = self.max_angle
        return p


@wp.struct
class ScrewParams:
    """``ScrewSpec`` as a Warp struct for kernels."""

    pitch: float
    max_angle: float
    head_height: float
    head_radius: float
    socket_depth: float
    clearance: float
    lead_in: float
    tilt_clearance: float
    tilt_falloff: float
    engage_depth: float
    grip_torque: float
    running_torque: float
    thread_mu: float
    thread_d2: float
    slip_speed: float
    contact_stiffness: float
    contact_damping: float


@wp.func
def smooth_step(lo: float, hi: float, x: float) -> float:
    """0 below ``lo``, 1 above ``hi``, cubic in between."""
    t = wp.clamp((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


@wp.func
def spring(pen: float, rate: float, k: float, c: float) -> float:
    """Penalty force for penetration ``pen`` closing at ``rate``; never pulls."""
    if pen <= 0.0:
        return 0.0
    return wp.max(k * pen + c * rate, 0.0)


@wp.func
def bolt_top(seated_top: wp.vec3, angle: float, pitch: float, max_angle: float) -> wp.vec3:
    """Centre of the head's top face (the socket's mouth) at screwing angle ``angle``."""
    return seated_top + wp.vec3(0.0, 0.0, pitch * (max_angle - angle) / (2.0 * wp.pi))


@wp.kernel
def screw_substep_kernel(
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_com: wp.array[wp.vec3],
    bit_body: wp.array[wp.int32],
    bit_length: float,
    seated_top: wp.array[wp.vec3],
    bit_shape: wp.array[wp.int32],
    shape_mu: wp.array[float],
    spec: ScrewParams,
    dt: float,
    bolt_angle: wp.array[float],
    in_socket: wp.array[wp.int32],
    engagement: wp.array[float],
    bolt_force_sum: wp.array[wp.vec3],
    tool_force_sum: wp.array[wp.vec3],
    plate_force_max: wp.array[float],
    body_f: wp.array[wp.spatial_vector],
):
    """One substep of the bolt and the tip contacts of every world (see the module docstring).

    ``in_socket[w]`` (1 while the tip is inside the socket) is state carried between substeps.
    ``seated_top[w]`` is the centre of the head's top face when seated; the fixture plate (the
    nut's top face) lies one head height below it. Accumulates, over the env step, the force on the
    tool from the bolt (``bolt_force_sum``), from bolt and plate together (``tool_force_sum``) and
    the largest plate force (``plate_force_max``); writes the bit's ``body_f`` (overwriting it).
    """
    w = wp.tid()
    b = bit_body[w]
    pose = body_q[b]
    tip = wp.transform_point(pose, wp.vec3(0.0, 0.0, bit_length))
    axis = wp.transform_vector(pose, wp.vec3(0.0, 0.0, 1.0))
    com = wp.transform_point(pose, body_com[b])
    twist = body_qd[b]
    omega = wp.spatial_bottom(twist)
    tip_vel = wp.spatial_top(twist) + wp.cross(omega, tip - com)

    s = bolt_angle[w]
    top = bolt_top(seated_top[w], s, spec.pitch, spec.max_angle)
    rel = tip - top
    lateral = wp.vec3(rel[0], rel[1], 0.0)
    r = wp.length(lateral)
    outward = wp.vec3(0.0)
    if r > 1.0e-9:
        outward = lateral / r
    tilt = wp.acos(wp.clamp(-axis[2], -1.0, 1.0))
    mouth = spec.clearance + spec.lead_in
    closing = -tip_vel[2]
    k = spec.contact_stiffness
    c = spec.contact_damping

    force = wp.vec3(0.0)
    plate = wp.vec3(0.0)
    e = float(0.0)
    depth = -rel[2]
    entering = r < mouth and tilt < spec.tilt_clearance + spec.tilt_falloff
    inside = (in_socket[w] != 0 or entering) and depth > 0.0
    in_socket[w] = wp.where(inside, 1, 0)
    if inside:
        force += wp.vec3(0.0, 0.0, spring(depth - spec.socket_depth, closing, k, c))
        wall = wp.max(spec.clearance, mouth - depth)
        force -= outward * spring(r - wall, wp.dot(tip_vel, outward), k, c)
        e = 1.0 - smooth_step(spec.clearance, mouth, r)
        e *= 1.0 - smooth_step(spec.tilt_clearance, spec.tilt_clearance + spec.tilt_falloff, tilt)
        e *= wp.clamp(depth / spec.engage_depth, 0.0, 1.0)
    elif r < spec.head_radius:
        top_pen = depth
        side_pen = spec.head_radius - r
        if top_pen > 0.0:
            if top_pen <= side_pen:
                force += wp.vec3(0.0, 0.0, spring(top_pen, closing, k, c))
            else:
                force += outward * spring(side_pen, -wp.dot(tip_vel, outward), k, c)
    else:
        plate = wp.vec3(0.0, 0.0, spring(seated_top[w][2] - spec.head_height - tip[2], closing, k, c))

    # Quasi-static bolt: turns with the bit while the socket carries the thread friction.
    spin = -omega[2]
    thread_load = spec.thread_mu * 0.58 * spec.thread_d2 * wp.max(force[2], 0.0)
    friction_torque = spec.running_torque * shape_mu[bit_shape[w]] + thread_load
    capacity = e * spec.grip_torque
    blocked = (s >= spec.max_angle and spin > 0.0) or (s <= 0.0 and spin < 0.0)
    speed = float(0.0)
    reaction = capacity * wp.tanh(spin / spec.slip_speed)
    if capacity > friction_torque and not blocked:
        speed = spin
        reaction = friction_torque * wp.tanh(spin / spec.slip_speed)
    bolt_angle[w] = wp.clamp(s + speed * dt, 0.0, spec.max_angle)
    engagement[w] = e

    total = force + plate
    bolt_force_sum[w] = bolt_force_sum[w] + force
    tool_force_sum[w] = tool_force_sum[w] + total
    plate_force_max[w] = wp.max(plate_force_max[w], wp.length(plate))
    torque = wp.cross(tip - com, total) + wp.vec3(0.0, 0.0, reaction)
    body_f[b] = wp.spatial_vector(total, torque)
