"""``PlanetaryTraversal-v0``: a rover tracks 0.15 m/s along a line across a Martian obstacle course.

TASKS.md section 1: Mars gravity, 25 Hz control (0.02 s x 2), 120 s episodes that only truncate.
Twelve joint drives (``robots/rover.py``, SRB's gains, effort, armature and friction) on MuJoCo-Warp,
which holds wheel speed under load; the 0.15 m/s target is 56% of the rover's 0.267 m/s top speed.
At reset each world stores its start position and heading; the line runs through them.

Progress is the distance made good along the line against what the target speed would have covered
in the same time, times a lateral factor: ``clip(s / (0.15 t), 0, 1) * exp(-|lat|)`` for the distance
``s`` along the line from the start, the elapsed time ``t`` and the lateral offset ``lat`` [m]. The
episode scores its final value (``episode_progress = "final"``): a parked rover scores 0, one that
keeps the target speed on the line 1. The reward keeps SRB's velocity-progress term
``V = exp(-|lat|) * exp(-min(v.d - 0.15, 0)^2 / 0.05)``, which a parked rover already gets 0.64 of.

The degradation ``wheel_failure`` seizes the front-right wheel's steering and drive joints where the
failure finds them, as the paper locks them; both ignore their actions, and the wheel drags. The
rover can still do the task: rolling the front axle against its 15 deg limit lifts that wheel off
the ground, and the other three drive at full speed (``experiments/scripted_rover.py``).
``seized_steer_angle=SEIZED_STEER_ANGLE`` seizes the steer at 20 deg toe-in instead.

Observations: ``state`` (7) = lateral offset / 2 clipped to +-1, rot6d robot->line heading;
``proprio`` = SRB's IMU only (linear acceleration and angular velocity, body frame, 6) by default;
``proprio="joints"`` adds the 12 joint positions and 12 velocities (30), which show a seized wheel
directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import newton
import numpy as np
import warp as wp

from .. import rewards
from ..degradation import ActuatorFailure, Degradation
from ..geometry import quat_from_rpy, rot6d
from ..randomization import Randomization
from ..robots import rover
from ..task import Sim, Task, TaskConfig
from ..terrain import Course, TerrainConfig, add_course, flat_course, generate_course, incline_course
from ..validation import check_real

REWARD_NORMALISER = 40.0
NUM_JOINTS = wp.constant(rover.NUM_JOINTS)
NUM_WHEELS = wp.constant(4)
ROOT_COORDS = wp.constant(7)
"""Free-joint coordinates (position, xyzw quaternion) before the actuated joints of each world."""
ROOT_DOFS = wp.constant(6)

TERRAINS = ("course", "flat", "incline")
PROPRIO_SIZES = {"imu": 6, "joints": 6 + 2 * rover.NUM_JOINTS}
"""``proprio`` observation options and their sizes."""
SEIZED_STEER_ANGLE = math.radians(20.0)
"""A toe-in angle [rad] at which ``wheel_failure`` can seize the front-right steering joint
(``PlanetaryTraversalConfig.seized_steer_angle``; the task's failure before it followed the paper)."""

LOCK_STIFFNESS = 2.0e4
"""Drive stiffness [N m / rad] that holds a seized joint inside 1 mrad under the ~10 N m loads of
random driving (measured peaks near 100 N m, hence the effort limit)."""
LOCK_DAMPING = 500.0
"""Drive damping [N m s / rad] of a seized joint (2000 made MuJoCo-Warp diverge under random driving)."""
LOCK_EFFORT = 1.0e4


@dataclass(frozen=True)
class PlanetaryTraversalConfig(TaskConfig):
    """Timing, command, terrain and reset ranges of ``PlanetaryTraversal-v0``.

    One MuJoCo-Warp step per 0.02-s physics step holds every check of the task's tests (speed,
    steering, slope, joint locks, 100 K random world-steps); raise ``substeps`` for finer contact.

    Attributes:
        target_speed: speed to track along the line, m/s.
        speed_tolerance: m^2/s^2; the reward's velocity progress is ``exp(-shortfall^2 / speed_tolerance)``
            for the speed ``shortfall`` below ``target_speed`` (SRB: 0.05, which pays a parked rover 0.64).
        spawn_jitter: start position in U(-x, x) metres per axis around a spawn pad; yaw is U(-pi, pi).
        terrain: ``"course"`` (the procedural obstacle course), ``"flat"`` or ``"incline"``.
        terrain_seed: seed of the course.
        incline_grade: rise over run of the ``"incline"`` terrain (it rises along +x).
        course: sizes and feature ranges of the course.
        proprio: ``"imu"`` (SRB: IMU acceleration and angular velocity) or ``"joints"`` (also joint
            positions and velocities).
        seized_steer_angle: ``None`` (the paper's lock) seizes the front-right steering joint
            wherever it is when ``wheel_failure`` strikes; an angle [rad] moves it there and seizes it.
        solver_iterations, line_search_iterations: MuJoCo-Warp solver limits (MuJoCo's defaults).
            On GPU the slowest world sets the iteration count of all; at 10 / 10 the line search
            sometimes stops early (MuJoCo-Warp prints a warning).
    """

    physics_dt: float = 0.02
    decimation: int = 2
    episode_steps: int = 3000
    substeps: int = 1
    target_speed: float = 0.15
    speed_tolerance: float = 0.05
    spawn_jitter: float = 0.1
    terrain: str = "course"
    terrain_seed: int = 0
    incline_grade: float = 0.3
    course: TerrainConfig = field(default_factory=TerrainConfig)
    proprio: str = "imu"
    seized_steer_angle: float | None = None
    solver_iterations: int = 100
    line_search_iterations: int = 50

    def validate(self) -> None:
        super().validate()
        if self.terrain not in TERRAINS:
            raise ValueError(f"terrain must be one of {TERRAINS}, got {self.terrain!r}")
        if self.proprio not in PROPRIO_SIZES:
            raise ValueError(f"proprio must be one of {sorted(PROPRIO_SIZES)}, got {self.proprio!r}")
        check_real(f"{type(self).__qualname__}.speed_tolerance", self.speed_tolerance, low=0.0, low_open=True)


@wp.kernel
def _apply_actions_kernel(
    actions: wp.array2d[float], joint_q: wp.array[float],
    coord_index: wp.array2d[wp.int32], dof_index: wp.array2d[wp.int32],
    action_scale: wp.array[float], max_speed: wp.array[float], kd_over_kp: wp.array[float],
    locked: wp.array2d[wp.int32], lock_q: wp.array2d[float],
    target_q: wp.array[float], target_qd: wp.array[float],
):
    """Wheels: target speed ``scale * a``; others: target ``q + scale * a``. Both respect the velocity
    caps: a PD drive moves at ``kp / kd * error``, so the position error is capped at ``cap * kd / kp``."""
    w, j = wp.tid()
    qi = coord_index[w, j]
    di = dof_index[w, j]
    a = wp.clamp(actions[w, j], -1.0, 1.0)
    if locked[w, j] != 0:
        target_q[qi] = lock_q[w, j]
        target_qd[di] = 0.0
    elif j < NUM_WHEELS:
        target_q[qi] = joint_q[qi]
        target_qd[di] = wp.clamp(action_scale[j] * a, -max_speed[j], max_speed[j])
    else:
        window = max_speed[j] * kd_over_kp[j]
        target_q[qi] = joint_q[qi] + wp.clamp(action_scale[j] * a, -window, window)
        target_qd[di] = 0.0


@wp.func
def _line_frame(p: wp.vec3, start: wp.vec3, heading: wp.vec3):
    """Signed lateral offset (left of the line positive) of ``p`` from the line through ``start``."""
    r = p - start
    return heading[0] * r[1] - heading[1] * r[0]


@wp.func
def traversal_reward(rate: float, lateral: float, speed_along: float, up_z: float, target_speed: float,
                     speed_tolerance: float):
    """Sum of SRB's five terms (unnormalised) from the mean squared action change, the lateral offset [m],
    the velocity along the line [m/s] and the z of the body's up axis (< 0: rolled or pitched past 90 deg);
    ``speed_tolerance`` [m^2/s^2] divides the squared speed shortfall in the velocity progress."""
    lat = wp.abs(lateral)
    shortfall = wp.min(speed_along - target_speed, 0.0)
    velocity_progress = wp.exp(-lat) * wp.exp(-shortfall * shortfall / speed_tolerance)
    r = rewards.linear(rate, -0.05, 4.0)
    r += rewards.linear(1.0 - wp.exp(-lat), -1.0, 4.0)
    r += rewards.linear(velocity_progress, 8.0, 8.0)
    r += rewards.linear(velocity_progress * (1.0 - wp.tanh(rate / 0.2)), 32.0, 32.0)
    r += rewards.threshold_above(-up_z, 0.0, -16.0)
    return r


@wp.func
def traversal_progress(along: float, lateral: float, elapsed: float, target_speed: float):
    """``clip(along / (target_speed * elapsed), 0, 1) * exp(-|lateral|)``: distance made good [m] against
    what the target speed would have covered in ``elapsed`` seconds, times a lateral factor."""
    made_good = wp.clamp(along / (target_speed * wp.max(elapsed, 1.0e-6)), 0.0, 1.0)
    return made_good * wp.exp(-wp.abs(lateral))


@wp.kernel
def _evaluate_kernel(
    root_body: wp.array[wp.int32], body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
    gravity: wp.array[wp.vec3], control_dt: float, target_speed: float, speed_tolerance: float,
    actions: wp.array2d[float], last_actions: wp.array2d[float],
    start: wp.array[wp.vec3], heading: wp.array[wp.vec3],
    prev_velocity: wp.array[wp.vec3], imu_acceleration: wp.array[wp.vec3], elapsed_steps: wp.array[wp.int32],
    reward: wp.array[float], progress: wp.array[float], terminated: wp.array[wp.bool],
):
    w = wp.tid()
    b = root_body[w]
    X = body_q[b]
    rot = wp.transform_get_rotation(X)
    v = wp.spatial_top(body_qd[b])
    imu_acceleration[w] = wp.quat_rotate_inv(rot, (v - prev_velocity[w]) / control_dt - gravity[w])
    prev_velocity[w] = v

    rate = float(0.0)
    for i in range(NUM_JOINTS):
        da = actions[w, i] - last_actions[w, i]
        rate += da * da
    rate = rate / float(NUM_JOINTS)
    p = wp.transform_get_translation(X)
    lat = _line_frame(p, start[w], heading[w])
    up_z = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, 1.0))[2]
    reward[w] = traversal_reward(rate, lat, wp.dot(v, heading[w]), up_z, target_speed,
                                 speed_tolerance) / REWARD_NORMALISER
    n = elapsed_steps[w] + 1
    elapsed_steps[w] = n
    along = wp.dot(p - start[w], heading[w])
    progress[w] = traversal_progress(along, lat, float(n) * control_dt, target_speed)
    terminated[w] = False


@wp.kernel
def _observe_kernel(
    root_body: wp.array[wp.int32], body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float], joint_qd: wp.array[float],
    coord_index: wp.array2d[wp.int32], dof_index: wp.array2d[wp.int32],
    start: wp.array[wp.vec3], heading: wp.array[wp.vec3], heading_rot: wp.array[wp.quat],
    imu_acceleration: wp.array[wp.vec3],
    state_obs: wp.array2d[float], proprio_obs: wp.array2d[float],
):
    w = wp.tid()
    b = root_body[w]
    X = body_q[b]
    rot = wp.transform_get_rotation(X)
    lat = _line_frame(wp.transform_get_translation(X), start[w], heading[w])
    state_obs[w, 0] = wp.clamp(lat / 2.0, -1.0, 1.0)
    rel = rot6d(wp.quat_inverse(rot) * heading_rot[w])
    for i in range(6):
        state_obs[w, 1 + i] = rel[i]
    omega = wp.quat_rotate_inv(rot, wp.spatial_bottom(body_qd[b]))
    for i in range(3):
        proprio_obs[w, i] = imu_acceleration[w][i]
        proprio_obs[w, 3 + i] = omega[i]
    if proprio_obs.shape[1] > 6:
        for j in range(NUM_JOINTS):
            proprio_obs[w, 6 + j] = joint_q[coord_index[w, j]]
            proprio_obs[w, 6 + NUM_JOINTS + j] = joint_qd[dof_index[w, j]]


@wp.kernel
def _reset_kernel(
    mask: wp.array[wp.bool], rng: wp.array[wp.uint32],
    spawn_xyz: wp.array[wp.vec3], jitter: float, ride_height: float,
    coord_stride: int, dof_stride: int,
    coord_index: wp.array2d[wp.int32], dof_index: wp.array2d[wp.int32],
    locked: wp.array2d[wp.int32], lock_q: wp.array2d[float],
    joint_q: wp.array[float], joint_qd: wp.array[float], target_q: wp.array[float], target_qd: wp.array[float],
    start: wp.array[wp.vec3], heading: wp.array[wp.vec3], heading_rot: wp.array[wp.quat],
    prev_velocity: wp.array[wp.vec3], imu_acceleration: wp.array[wp.vec3], elapsed_steps: wp.array[wp.int32],
):
    w = wp.tid()
    if not mask[w]:
        return
    s = rng[w]
    elapsed_steps[w] = 0
    pad = spawn_xyz[wp.min(int(wp.randf(s) * float(spawn_xyz.shape[0])), spawn_xyz.shape[0] - 1)]
    p = wp.vec3(pad[0] + wp.randf(s, -jitter, jitter), pad[1] + wp.randf(s, -jitter, jitter), pad[2] + ride_height)
    yaw = wp.randf(s, -wp.pi, wp.pi)
    q = quat_from_rpy(0.0, 0.0, yaw)
    c = w * coord_stride
    d = w * dof_stride
    for i in range(3):
        joint_q[c + i] = p[i]
    for i in range(4):
        joint_q[c + 3 + i] = q[i]
    for i in range(ROOT_DOFS):
        joint_qd[d + i] = 0.0
    for j in range(NUM_JOINTS):
        qj = float(0.0)
        if locked[w, j] != 0:  # a seized joint stays where it seized
            qj = lock_q[w, j]
        joint_q[coord_index[w, j]] = qj
        target_q[coord_index[w, j]] = qj
        joint_qd[dof_index[w, j]] = 0.0
        target_qd[dof_index[w, j]] = 0.0
    start[w] = p
    heading[w] = wp.vec3(wp.cos(yaw), wp.sin(yaw), 0.0)
    heading_rot[w] = q
    prev_velocity[w] = wp.vec3()
    imu_acceleration[w] = wp.vec3()
    rng[w] = s


def _make_course(config: PlanetaryTraversalConfig) -> Course:
    if config.terrain == "flat":
        return flat_course(config.course)
    if config.terrain == "incline":
        return incline_course(config.course, config.incline_grade)
    return generate_course(config.course, config.terrain_seed)


class PlanetaryTraversal(Task):
    """Drive a 12-actuator rover along a line at 0.15 m/s across a procedural Martian obstacle course."""

    task_id = "PlanetaryTraversal-v0"
    Config = PlanetaryTraversalConfig
    action_dim = rover.NUM_JOINTS
    observation_sizes = {"state": 7, "proprio": PROPRIO_SIZES["imu"]}
    """SRB's default; ``proprio="joints"`` widens ``proprio`` (the instance's ``observation_sizes``)."""
    gravity = (0.0, 0.0, -3.72)
    root_body = 0
    degradations = {
        "wheel_failure": ActuatorFailure(
            name="wheel_failure",
            description="the front-right wheel's steering and drive seize where they are",
            actuators=(rover.FRONT_RIGHT_WHEEL, rover.FRONT_RIGHT_STEER), mode="lock"),
    }
    default_randomization = Randomization(
        push_interval=(30.0, 60.0), push_linear=(0.25, 0.25, 0.05),
        push_angular=(math.radians(5.0), math.radians(5.0), math.radians(10.0)),
    )
    reset_notifies_solver = True
    episode_progress = "final"
    config: PlanetaryTraversalConfig

    def __init__(self, num_worlds: int, device: wp.context.Device, config: TaskConfig,
                 randomization: Randomization, seed: int):
        super().__init__(num_worlds, device, config, randomization, seed)
        self.observation_sizes = {"state": 7, "proprio": PROPRIO_SIZES[self.config.proprio]}
        self.course = _make_course(self.config)
        self.geometry = rover.RoverGeometry()

    def create_builder(self) -> newton.ModelBuilder:
        builder = super().create_builder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        return builder

    def build_template(self, builder: newton.ModelBuilder) -> None:
        # built clear above the course, so that the initial MuJoCo contact count stays small
        base = float(self.course.heights.max()) + 1.0
        self.joint_index = rover.add_rover(builder, self.geometry, base_height=base)

    def build_scene(self, scene: newton.ModelBuilder) -> None:
        add_course(scene, self.course)

    def create_solver(self, model: newton.Model) -> newton.solvers.SolverBase:
        # Per world: 4 wheels and the chassis, up to 4 heightfield contacts each, 4 rows per contact.
        # impratio 10 stiffens friction against normal forces: without it MuJoCo's soft friction lets
        # a braked rover creep down a 0.3 slope at ~2 mm/s.
        c = self.config
        return newton.solvers.SolverMuJoCo(model, nconmax=24, njmax=120, impratio=10.0,
                                           iterations=c.solver_iterations, ls_iterations=c.line_search_iterations)

    def setup(self, sim: Sim) -> None:
        super().setup(sim)
        W, dev, model = self.num_worlds, sim.device, sim.model
        self.coord_stride = model.joint_coord_count // W
        self.dof_stride = model.joint_dof_count // W
        joints_per_world = model.joint_count // W
        local = np.array([self.joint_index[n] for n in rover.JOINT_NAMES])
        joints = np.arange(W)[:, None] * joints_per_world + local[None, :]
        self.coord_index = wp.array(model.joint_q_start.numpy()[joints].astype(np.int32), dtype=wp.int32, device=dev)
        self.dof_index_np = model.joint_qd_start.numpy()[joints].astype(np.int32)
        self.dof_index = wp.array(self.dof_index_np, dtype=wp.int32, device=dev)
        drives = rover.JOINT_DRIVES
        self.action_scale = wp.array([d.action_scale for d in drives], dtype=float, device=dev)
        self.max_speed = wp.array([d.max_speed for d in drives], dtype=float, device=dev)
        self.kd_over_kp = wp.array([d.kd / d.kp if d.kp > 0 else 0.0 for d in drives], dtype=float, device=dev)
        self.locked = wp.zeros((W, rover.NUM_JOINTS), dtype=wp.int32, device=dev)
        self.lock_q = wp.zeros((W, rover.NUM_JOINTS), dtype=float, device=dev)
        self.spawn_xyz = wp.array(self.course.spawn_xyz, dtype=wp.vec3, device=dev)
        self.start = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.heading = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.heading_rot = wp.zeros(W, dtype=wp.quat, device=dev)
        self.prev_velocity = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.imu_acceleration = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.elapsed_steps = wp.zeros(W, dtype=wp.int32, device=dev)
        self.nominal_gains = {k: getattr(model, k).numpy().copy()
                              for k in ("joint_target_ke", "joint_target_kd", "joint_effort_limit")}

    def apply_actions(self) -> None:
        ctrl = self.sim.control
        wp.launch(_apply_actions_kernel, dim=(self.num_worlds, rover.NUM_JOINTS), device=self.sim.device, inputs=[
            self.actions, self.sim.state.joint_q, self.coord_index, self.dof_index,
            self.action_scale, self.max_speed, self.kd_over_kp, self.locked, self.lock_q,
        ], outputs=[ctrl.joint_target_q, ctrl.joint_target_qd])

    def evaluate(self) -> None:
        s = self.sim.state
        wp.launch(_evaluate_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.root_bodies, s.body_q, s.body_qd, self.sim.model.gravity, self.config.control_dt,
            self.config.target_speed, self.config.speed_tolerance, self.actions, self.last_actions, self.start,
            self.heading, self.prev_velocity, self.imu_acceleration, self.elapsed_steps,
        ], outputs=[self.reward, self.progress, self.terminated])

    def observe(self) -> None:
        s = self.sim.state
        wp.launch(_observe_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.root_bodies, s.body_q, s.body_qd, s.joint_q, s.joint_qd, self.coord_index, self.dof_index,
            self.start, self.heading, self.heading_rot, self.imu_acceleration,
        ], outputs=[self.obs["state"], self.obs["proprio"]])

    def reset_worlds(self, mask: wp.array) -> None:
        s, ctrl, c = self.sim.state, self.sim.control, self.config
        wp.launch(_reset_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            mask, self.rng, self.spawn_xyz, c.spawn_jitter, self.geometry.ride_height + 0.02,
            self.coord_stride, self.dof_stride, self.coord_index, self.dof_index, self.locked, self.lock_q,
        ], outputs=[s.joint_q, s.joint_qd, ctrl.joint_target_q, ctrl.joint_target_qd,
                    self.start, self.heading, self.heading_rot, self.prev_velocity, self.imu_acceleration,
                    self.elapsed_steps])
        newton.eval_fk(self.sim.model, s.joint_q, s.joint_qd, s, mask=mask)

    def apply_degradation(self, degradation: Degradation | None, worlds: np.ndarray) -> None:
        """Seize (or free) the degradation's joints in ``worlds``: both stop at once, the steering
        joint at ``config.seized_steer_angle`` (it is moved there now; ``None``: where it is), the
        wheel where it is.

        A seized joint's drive is made stiff (``LOCK_*``) and its target pinned, so it resists motion;
        its action is ignored by the action kernel.
        """
        model, state = self.sim.model, self.sim.state
        locked = self.locked.numpy()
        lock_q = self.lock_q.numpy()
        locked[worlds] = 0
        if degradation is not None:
            joints = list(degradation.actuators)
            coords = self.coord_index.numpy()
            joint_q, joint_qd = state.joint_q.numpy(), state.joint_qd.numpy()
            sel = np.ix_(worlds, joints)
            locked[sel] = 1
            lock_q[sel] = joint_q[coords][sel]
            angle = self.config.seized_steer_angle
            if rover.FRONT_RIGHT_STEER in joints and angle is not None:
                lock_q[worlds, rover.FRONT_RIGHT_STEER] = angle
                joint_q[coords[worlds, rover.FRONT_RIGHT_STEER]] = angle
            joint_qd[self.dof_index_np[sel]] = 0.0  # a seized joint stops at once
            state.joint_q.assign(joint_q)
            state.joint_qd.assign(joint_qd)
            newton.eval_fk(model, state.joint_q, state.joint_qd, state)
        gains = {k: v.copy() for k, v in self.nominal_gains.items()}
        dofs = self.dof_index_np[locked.astype(bool)]
        gains["joint_target_ke"][dofs] = LOCK_STIFFNESS
        gains["joint_target_kd"][dofs] = LOCK_DAMPING
        gains["joint_effort_limit"][dofs] = LOCK_EFFORT
        for name, value in gains.items():
            getattr(model, name).assign(value)
        self.locked.assign(locked)
        self.lock_q.assign(lock_q)
        self.sim.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_PROPERTIES)

    def camera(self, world: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Behind and above the rover, looking along its heading."""
        root = int(self.root_bodies.numpy()[world])
        centre = self.sim.state.body_q.numpy()[root, :3]
        heading = self.heading.numpy()[world]
        eye = centre - 1.6 * heading + np.array([0.0, 0.0, 1.0])
        return tuple(eye.tolist()), tuple((centre + 0.6 * heading).tolist())
