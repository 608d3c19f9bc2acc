"""``Screwdriving-v0``: a 7-DOF arm seats an M8 bolt with an electric screwdriver (TASKS.md 3).

50 Hz control (0.002 s x 10), 15 s episodes (750 steps) that only truncate. The arm
(``robots/arm.py``) is simulated by MuJoCo-Warp with gravity off and its drives at kp 4000, kd 800;
the bolt, its socket and the fixture plate are the reduced contact and thread model of
``newton_tasks/screw_thread.py``, one kernel per physics step over all worlds, on CPU or GPU.

Actions (7): ``a[0:3]`` a base-frame translation and ``a[3:6]`` a base-frame rotation vector, both
x 0.1, added to each world's commanded TCP pose (kept within 5 cm / 0.5 rad of the nominal TCP);
one damped least-squares IK step on the nominal kinematics turns the command into joint targets
every control step, so a zero action holds the last command. ``a[6] < 0`` runs the bit at
4 pi rad/s (tightening), otherwise its velocity target is zero.

Observations: ``state`` (24) = nominal-TCP->socket position and rot6d (the socket frame has z along
the bolt axis, into the socket), bolt->seated position and rot6d, bolt angular velocity, mean
force on the tool over the step; ``proprio`` (23) = nominal TCP position and rot6d in the base frame,
joint positions and velocities. The TCP in observations and IK is always the nominal one, so the
``tool_misalignment`` bend (15 deg about the flange x-axis, in the physical model only) is unseen.

Rewards (SRB's 13 terms, ``screwdriving_reward``) use the physical tool: the tip's distance to the socket
floor, the tool axis' alignment with straight down, etc. The bolt rides on its thread axis and cannot
tilt or drift in this model: SRB's bolt-tilt term (-64) and bolt-drift term (-256 when the bolt is
more than 7.5 cm off the nut axis) are computed from the bolt's pose and stay zero, and the depth
term's gate (bolt near the nut and upright) is always open. Both bounds still count in the
normaliser, SRB's rule for a finite horizon: ``max(best, |worst|)`` of the per-step term bounds
(best 2744, worst 332.5) times the episode length, so an episode's return lies in [-1, 1].

Progress: the fraction of the 3.75 mm travel the bolt has been driven, in [0, 1] (0 untouched,
1 seated); the episode scores its *final* value (``episode_progress = "final"``), which
``info["episode"]["progress"]``, ``sb3_dreamer.evaluation`` and the examples all report.

Choices where TASKS.md leaves room: the action moves a persistent command rather than the measured
TCP, because the overdamped drives lag by ~0.2 s and a command relative to the measured pose would
stop the arm half-way whenever the action returns to zero. "Robot contact" is the tool pressing on
the fixture plate, "tool-bolt contact" the mean force between bit and bolt (sigmoid steepness
1 / N); the screwing term is Scaled 128 with limit 128 (it saturates at pi rad/s, a quarter of the
bit's top speed); the action rate is the mean over the 7 actions. Domain randomisation: link, tool and bit
masses and inertias x U(0.8, 1.2), centres of mass +-1 cm, friction U(0.4, 1.0) (it scales the
thread's running torque), and a persistent wrench on the tool (+-5 N, +-0.2 N m per axis) redrawn
every 2-5 s; gravity terms are off, as the arm is gravity-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import newton
import numpy as np
import warp as wp

from .. import rewards
from ..degradation import Degradation, MountMisalignment
from ..geometry import rot6d
from ..randomization import Randomization
from ..robots import arm
from ..screw_thread import ScrewSpec, bolt_top, screw_substep_kernel
from ..task import Sim, Task, TaskConfig

REWARD_BOUNDS = {
    "action_rate": -4.0, "joint_torque": -4.0, "joint_acceleration": -4.0, "robot_contact": -0.5,
    "tool_down": 8.0, "bolt_tilt": -64.0, "distance": 12.0, "distance_close": 32.0, "distance_precise": 512.0,
    "tool_contact": 4.0, "screwing": 128.0, "bolt_drift": -256.0, "depth": 2048.0,
}
"""Per-step bound of each of SRB's 13 terms (TASKS.md order), signed: + for rewards, - for penalties."""
REWARD_PER_STEP_NORMALISER = max(sum(b for b in REWARD_BOUNDS.values() if b > 0),
                                 -sum(b for b in REWARD_BOUNDS.values() if b < 0))
"""SRB's rule: ``max(best, |worst|)`` of the per-step bounds (2744); times the episode length per episode."""
ROBOT_CONTACT_LIMIT = 10.0
TOOL_CONTACT_THRESHOLD = 5.0
BOLT_DRIFT_LIMIT = 0.075
"""Horizontal distance [m] of the bolt from the nut axis past which the bolt-drift penalty fires."""
DEPTH_SCALE = 0.00075
BOLT_UPRIGHT = 0.99
"""Bolt axis z above which it counts as upright for the depth term's gate."""
SOCKET_DOWN = wp.quat(1.0, 0.0, 0.0, 0.0)
"""Socket frame in the base frame: z along the bolt axis into the socket (a half turn about x)."""


@dataclass(frozen=True)
class ScrewdrivingConfig(TaskConfig):
    """Timing, action mapping, reset and bolt constants of ``Screwdriving-v0``.

    Attributes:
        action_scale: metres and radians of TCP command per unit action.
        ik_damping: damping of the least-squares IK step.
        command_leash: largest distance [m] / angle [rad] of the command from the nominal TCP.
        reset_noise_deg: joint angles start at ``arm.Q_INIT_DEG`` +- this, uniformly.
        nut_position: base-frame position of the nut's top face centre, where the seated head sits.
        screw: geometry and contact constants of bolt, socket and plate.
    """

    physics_dt: float = 0.002
    decimation: int = 10
    episode_steps: int = 750
    substeps: int = 1
    action_scale: float = 0.1
    ik_damping: float = 0.05
    command_leash: tuple[float, float] = (0.05, 0.5)
    reset_noise_deg: float = 5.0
    nut_position: tuple[float, float, float] = (0.65, 0.0, 0.493)
    screw: ScrewSpec = field(default_factory=ScrewSpec)


@wp.kernel
def _bit_command_kernel(
    actions: wp.array2d[float], bit_dof: wp.array[wp.int32], speed: float,
    target_qd: wp.array[float],
    bolt_force_sum: wp.array[wp.vec3], tool_force_sum: wp.array[wp.vec3], plate_force_max: wp.array[float],
):
    """Bit velocity target from ``actions[:, 6]`` (negative: tighten); clears the step's force sums."""
    w = wp.tid()
    target_qd[bit_dof[w]] = wp.where(actions[w, 6] < 0.0, speed, 0.0)
    bolt_force_sum[w] = wp.vec3(0.0)
    tool_force_sum[w] = wp.vec3(0.0)
    plate_force_max[w] = 0.0


@wp.func
def screwdriving_reward(rate: float, torque_sq: float, acc_sq: float, plate_force: float, down: float,
                        distance: float, tool_force: float, spin: float, drift: float, bolt_up: float,
                        remaining: float):
    """Sum of SRB's terms (unnormalised): the bolt-tilt term is zero while ``bolt_up`` is 1, as here."""
    r = rewards.linear(rate, -0.1, 4.0)
    r += rewards.linear(torque_sq, -2.5e-5, 4.0)
    r += rewards.linear(acc_sq, -5.0e-4, 4.0)
    r += rewards.threshold_above(plate_force, ROBOT_CONTACT_LIMIT, -0.5)
    r += rewards.gaussian_tracking(down, 1.0, 0.04, 8.0)
    r += rewards.linear(wp.tanh((1.0 - bolt_up) / 0.05), -64.0, 64.0)
    r += rewards.hyperbolic(distance, 12.0, 0.4)
    r += rewards.hyperbolic(distance, 32.0, 0.02)
    r += rewards.hyperbolic(distance, 512.0, 0.005)
    r += rewards.soft_threshold(tool_force, TOOL_CONTACT_THRESHOLD, 1.0, 4.0)
    r += rewards.scaled(spin / wp.pi, 128.0, 128.0)
    too_far = drift > BOLT_DRIFT_LIMIT
    r += rewards.threshold_above(drift, BOLT_DRIFT_LIMIT, -256.0)
    if not too_far and bolt_up > BOLT_UPRIGHT:
        r += rewards.linear(1.0 - wp.tanh(wp.max(remaining, 0.0) / DEPTH_SCALE), 2048.0, 2048.0)
    return r


@wp.kernel
def _evaluate_kernel(
    joint_q: wp.array[float], joint_qd: wp.array[float], target_q: wp.array[float],
    coord_stride: int, dof_stride: int, effort_limit: wp.array[float], kp: float, kd: float,
    body_q: wp.array[wp.transform], bit_body: wp.array[wp.int32], bit_length: float,
    seated_top: wp.array[wp.vec3], bolt_angle: wp.array[float],
    spec_pitch: float, spec_max_angle: float, spec_socket_depth: float,
    actions: wp.array2d[float], last_actions: wp.array2d[float],
    bolt_force_sum: wp.array[wp.vec3], plate_force_max: wp.array[float], force_scale: float,
    control_dt: float, normaliser: float,
    prev_qd: wp.array2d[float], prev_angle: wp.array[float], bolt_rate: wp.array[float],
    reward: wp.array[float], progress: wp.array[float], terminated: wp.array[wp.bool],
):
    w = wp.tid()
    torque_sq = float(0.0)
    acc_sq = float(0.0)
    for j in range(7):
        q = joint_q[w * coord_stride + j]
        qd = joint_qd[w * dof_stride + j]
        tau = wp.clamp(kp * (target_q[w * coord_stride + j] - q) - kd * qd, -effort_limit[j], effort_limit[j])
        torque_sq += tau * tau
        acc = (qd - prev_qd[w, j]) / control_dt
        acc_sq += acc * acc
        prev_qd[w, j] = qd
    rate = float(0.0)
    for i in range(actions.shape[1]):
        da = actions[w, i] - last_actions[w, i]
        rate += da * da
    rate = rate / float(actions.shape[1])

    pose = body_q[bit_body[w]]
    tip = wp.transform_point(pose, wp.vec3(0.0, 0.0, bit_length))
    down = -wp.transform_vector(pose, wp.vec3(0.0, 0.0, 1.0))[2]
    s = bolt_angle[w]
    mouth = bolt_top(seated_top[w], s, spec_pitch, spec_max_angle)
    floor = mouth - wp.vec3(0.0, 0.0, spec_socket_depth)
    d = wp.length(tip - floor)
    drift = wp.length(wp.vec3(mouth[0] - seated_top[w][0], mouth[1] - seated_top[w][1], 0.0))
    bolt_up = float(1.0)  # the bolt's axis z: it rides on the fixed thread axis
    remaining = mouth[2] - seated_top[w][2]
    spin = (s - prev_angle[w]) / control_dt
    prev_angle[w] = s
    bolt_rate[w] = spin

    reward[w] = screwdriving_reward(rate, torque_sq, acc_sq, plate_force_max[w], down, d,
                                    wp.length(bolt_force_sum[w]) * force_scale, spin, drift, bolt_up,
                                    remaining) / normaliser
    progress[w] = s / spec_max_angle
    terminated[w] = False


@wp.kernel
def _observe_kernel(
    joint_q: wp.array[float], joint_qd: wp.array[float], coord_stride: int, dof_stride: int,
    joint_x: wp.array[wp.transform], tcp_x: wp.transform,
    seated_top: wp.array[wp.vec3], bolt_angle: wp.array[float], bolt_rate: wp.array[float],
    spec_pitch: float, spec_max_angle: float,
    tool_force_sum: wp.array[wp.vec3], force_scale: float,
    state_obs: wp.array2d[float], proprio_obs: wp.array2d[float],
):
    w = wp.tid()
    tcp = arm.panda_tcp(joint_q, w * coord_stride, joint_x, tcp_x)
    p = wp.transform_get_translation(tcp)
    rot = wp.transform_get_rotation(tcp)
    s = bolt_angle[w]
    mouth = bolt_top(seated_top[w], s, spec_pitch, spec_max_angle)
    to_socket = mouth - p
    to_seated = seated_top[w] - mouth
    force = tool_force_sum[w] * force_scale
    tcp_r6 = rot6d(rot)
    socket_r6 = rot6d(wp.quat_inverse(rot) * SOCKET_DOWN)
    seated_r6 = rot6d(wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), s - spec_max_angle))
    for i in range(3):
        state_obs[w, i] = to_socket[i]
        state_obs[w, 9 + i] = to_seated[i]
        state_obs[w, 21 + i] = force[i]
        proprio_obs[w, i] = p[i]
    state_obs[w, 18] = 0.0
    state_obs[w, 19] = 0.0
    state_obs[w, 20] = -bolt_rate[w]
    for i in range(6):
        state_obs[w, 3 + i] = socket_r6[i]
        state_obs[w, 12 + i] = seated_r6[i]
        proprio_obs[w, 3 + i] = tcp_r6[i]
    for j in range(7):
        proprio_obs[w, 9 + j] = joint_q[w * coord_stride + j]
        proprio_obs[w, 16 + j] = joint_qd[w * dof_stride + j]


@wp.kernel
def _reset_kernel(
    mask: wp.array[wp.bool], rng: wp.array[wp.uint32], q_init: wp.array[float], noise: float,
    q_lower: wp.array[float], q_upper: wp.array[float],
    coord_stride: int, dof_stride: int, joint_x: wp.array[wp.transform], tcp_x: wp.transform,
    joint_q: wp.array[float], joint_qd: wp.array[float], target_q: wp.array[float], target_qd: wp.array[float],
    command: wp.array[wp.transform], bolt_angle: wp.array[float], in_socket: wp.array[wp.int32],
    prev_angle: wp.array[float],
    bolt_rate: wp.array[float], prev_qd: wp.array2d[float], tool_force_sum: wp.array[wp.vec3],
):
    w = wp.tid()
    if not mask[w]:
        return
    s = rng[w]
    for j in range(7):
        q = wp.clamp(q_init[j] + wp.randf(s, -noise, noise), q_lower[j], q_upper[j])
        joint_q[w * coord_stride + j] = q
        target_q[w * coord_stride + j] = q
        joint_qd[w * dof_stride + j] = 0.0
        prev_qd[w, j] = 0.0
    joint_q[w * coord_stride + 7] = 0.0
    joint_qd[w * dof_stride + 7] = 0.0
    target_qd[w * dof_stride + 7] = 0.0
    rng[w] = s
    command[w] = arm.panda_tcp(joint_q, w * coord_stride, joint_x, tcp_x)
    bolt_angle[w] = 0.0
    in_socket[w] = 0
    prev_angle[w] = 0.0
    bolt_rate[w] = 0.0
    tool_force_sum[w] = wp.vec3(0.0)


def add_fixture_visuals(builder: newton.ModelBuilder, nut_position: tuple[float, float, float],
                        spec: ScrewSpec) -> None:
    """Static, visual-only fixture plate (its top face is the nut's) and bolt head (at its start height).

    Their physics lives in ``screw_thread``; these shapes only show up in renders and never collide.
    """
    cfg = newton.ModelBuilder.ShapeConfig(density=0.0, has_shape_collision=False, has_particle_collision=False)
    x, y, z = nut_position
    plate = wp.transform((x, y, z - 0.01), wp.quat_identity())
    builder.add_shape_box(-1, hx=0.08, hy=0.08, hz=0.01, xform=plate, cfg=cfg)
    head = 0.5 * spec.head_height
    start = wp.transform((x, y, z + spec.travel + head), wp.quat_identity())
    builder.add_shape_cylinder(-1, radius=spec.head_radius, half_height=head, xform=start, cfg=cfg)


class Screwdriving(Task):
    """Seat an M8 bolt with a screwdriver on a Panda-like arm; the bit must enter the hex socket."""

    task_id = "Screwdriving-v0"
    Config = ScrewdrivingConfig
    action_dim = 7
    observation_sizes = {"state": 24, "proprio": 23}
    gravity = (0.0, 0.0, 0.0)
    """The arm's links are gravity-free (TASKS.md); the bolt model has no weight of its own."""
    root_body = 7
    """The screwdriver body: external wrench disturbances act on the tool."""
    degradations = {
        "tool_misalignment": MountMisalignment(
            name="tool_misalignment",
            description="the screwdriver is mounted bent by 15 deg about the flange x-axis; IK and the "
                        "observed TCP keep the nominal kinematics",
            axis=(1.0, 0.0, 0.0), angle_deg=15.0),
    }
    default_randomization = Randomization(
        gravity_scale=None, gravity_tilt_deg=None,
        wrench_interval=(2.0, 5.0), wrench_force=(5.0, 5.0, 5.0), wrench_torque=(0.2, 0.2, 0.2),
    )
    """Masses, inertias, centres of mass, friction (which scales the thread friction) and tool wrenches."""
    reset_notifies_solver = True
    episode_progress = "final"
    config: ScrewdrivingConfig

    def create_builder(self) -> newton.ModelBuilder:
        builder = super().create_builder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        return builder

    def build_template(self, builder: newton.ModelBuilder) -> None:
        self.handles = arm.add_arm(builder)
        if self.handles.tool != self.root_body:
            raise RuntimeError(f"screwdriver body is {self.handles.tool}, expected root_body {self.root_body}")
        add_fixture_visuals(builder, self.config.nut_position, self.config.screw)

    def create_solver(self, model: newton.Model) -> newton.solvers.SolverBase:
        # Only the arm's joint limits constrain it (the tool's contacts are ours): few iterations suffice.
        return newton.solvers.SolverMuJoCo(model, disable_contacts=True, iterations=20, ls_iterations=10)

    def setup(self, sim: Sim) -> None:
        super().setup(sim)
        W, dev, model, h = self.num_worlds, sim.device, sim.model, self.handles
        c = self.config
        self.coord_stride = model.joint_coord_count // W
        self.dof_stride = model.joint_dof_count // W
        body_start = model.body_world_start.numpy()[:W]
        shape_start = model.shape_world_start.numpy()[:W]
        self.bit_body = wp.array((body_start + h.bit).astype(np.int32), dtype=wp.int32, device=dev)
        self.bit_shape = wp.array((shape_start + h.bit_shape).astype(np.int32), dtype=wp.int32, device=dev)
        bit_dofs = np.arange(W, dtype=np.int32) * self.dof_stride + arm.ARM_DOF
        self.bit_dof = wp.array(bit_dofs, dtype=wp.int32, device=dev)
        self.mount_joints = model.joint_world_start.numpy()[:W] + h.mount_joint
        self.kinematics = arm.NominalKinematics(dev)
        self.q_init = wp.array(np.radians(arm.Q_INIT_DEG), dtype=float, device=dev)
        self.effort_limit = wp.array(arm.EFFORT_LIMIT, dtype=float, device=dev)
        # Observations and IK are in the arm's base frame, and the nut is placed in it: every world's
        # base must be at the origin (``replicate`` with zero spacing; MuJoCo keeps worlds apart).
        roots = model.joint_X_p.numpy()[model.joint_world_start.numpy()[:W] + h.arm_joints[0]]
        if not np.allclose(roots, roots[0]):
            raise ValueError("Screwdriving-v0 needs every world's arm base at the same pose (replicate spacing 0)")
        seated = np.asarray(c.nut_position) + np.array((0.0, 0.0, c.screw.head_height))
        self.seated_top = wp.array(np.tile(seated, (W, 1)), dtype=wp.vec3, device=dev)
        self.screw_params = c.screw.params()
        self.command = wp.zeros(W, dtype=wp.transform, device=dev)
        self.bolt_angle = wp.zeros(W, dtype=float, device=dev)
        """Screwing angle [rad], 0 at the start, ``screw.max_angle`` when seated."""
        self.prev_angle = wp.zeros(W, dtype=float, device=dev)
        self.bolt_rate = wp.zeros(W, dtype=float, device=dev)
        self.in_socket = wp.zeros(W, dtype=wp.int32, device=dev)
        self.engagement = wp.zeros(W, dtype=float, device=dev)
        """Socket engagement in [0, 1] at the last physics step."""
        self.prev_qd = wp.zeros((W, arm.ARM_DOF), dtype=float, device=dev)
        self.bolt_force_sum = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.tool_force_sum = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.plate_force_max = wp.zeros(W, dtype=float, device=dev)
        self.force_scale = 1.0 / c.solver_steps
        self.reward_normaliser = REWARD_PER_STEP_NORMALISER * c.episode_steps

    def apply_actions(self) -> None:
        c, k, dev = self.config, self.kinematics, self.sim.device
        ctrl = self.sim.control
        wp.launch(arm.relative_pose_ik_kernel, dim=self.num_worlds, device=dev, inputs=[
            self.actions, c.action_scale, self.sim.state.joint_q, self.coord_stride, k.joint_x, k.tcp_x,
            k.q_lower, k.q_upper, k.max_offset, c.ik_damping, c.command_leash[0], c.command_leash[1],
        ], outputs=[self.command, ctrl.joint_target_q])
        wp.launch(_bit_command_kernel, dim=self.num_worlds, device=dev, inputs=[
            self.actions, self.bit_dof, arm.BIT_SPEED_LIMIT,
        ], outputs=[ctrl.joint_target_qd, self.bolt_force_sum, self.tool_force_sum, self.plate_force_max])

    def pre_substep(self, state: newton.State) -> None:
        super().pre_substep(state)
        wp.launch(screw_substep_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            state.body_q, state.body_qd, self.sim.model.body_com, self.bit_body, arm.BIT_LENGTH,
            self.seated_top, self.bit_shape, self.sim.model.shape_material_mu, self.screw_params, self.config.solver_dt,
        ], outputs=[self.bolt_angle, self.in_socket, self.engagement, self.bolt_force_sum, self.tool_force_sum,
                    self.plate_force_max, state.body_f])

    def evaluate(self) -> None:
        c, s, spec = self.config, self.sim.state, self.config.screw
        wp.launch(_evaluate_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            s.joint_q, s.joint_qd, self.sim.control.joint_target_q, self.coord_stride, self.dof_stride,
            self.effort_limit, arm.DRIVE_KP, arm.DRIVE_KD, s.body_q, self.bit_body, arm.BIT_LENGTH,
            self.seated_top, self.bolt_angle, spec.pitch, spec.max_angle, spec.socket_depth,
            self.actions, self.last_actions, self.bolt_force_sum, self.plate_force_max, self.force_scale,
            c.control_dt, self.reward_normaliser, self.prev_qd, self.prev_angle, self.bolt_rate,
        ], outputs=[self.reward, self.progress, self.terminated])

    def observe(self) -> None:
        s, k, spec = self.sim.state, self.kinematics, self.config.screw
        wp.launch(_observe_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            s.joint_q, s.joint_qd, self.coord_stride, self.dof_stride, k.joint_x, k.tcp_x,
            self.seated_top, self.bolt_angle, self.bolt_rate, spec.pitch, spec.max_angle,
            self.tool_force_sum, self.force_scale,
        ], outputs=[self.obs["state"], self.obs["proprio"]])

    def reset_worlds(self, mask: wp.array) -> None:
        s, k, ctrl = self.sim.state, self.kinematics, self.sim.control
        wp.launch(_reset_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            mask, self.rng, self.q_init, math.radians(self.config.reset_noise_deg), k.q_lower, k.q_upper,
            self.coord_stride, self.dof_stride, k.joint_x, k.tcp_x,
        ], outputs=[s.joint_q, s.joint_qd, ctrl.joint_target_q, ctrl.joint_target_qd, self.command,
                    self.bolt_angle, self.in_socket, self.prev_angle, self.bolt_rate, self.prev_qd,
                    self.tool_force_sum])
        newton.eval_fk(self.sim.model, s.joint_q, s.joint_qd, s, mask=mask)

    def apply_degradation(self, degradation: Degradation | None, worlds: np.ndarray) -> None:
        bend, axis = 0.0, (1.0, 0.0, 0.0)
        if degradation is not None:
            bend, axis = math.radians(degradation.angle_deg), degradation.axis
        model = self.sim.model
        x_p = model.joint_X_p.numpy()
        x_p[self.mount_joints[worlds]] = np.array(arm.mount_transform(bend, axis))
        model.joint_X_p.assign(x_p)
        self.sim.solver.notify_model_changed(newton.ModelFlags.JOINT_PROPERTIES)
        s = self.sim.state
        newton.eval_fk(model, s.joint_q, s.joint_qd, s)

    def camera(self, world: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (0.95, -0.5, 0.75), (0.6, 0.0, 0.5)
