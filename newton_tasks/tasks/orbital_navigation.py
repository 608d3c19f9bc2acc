"""``OrbitalNavigation-v0``: a thruster-driven spacecraft follows a randomly walking target (TASKS.md 2).

Zero gravity, 10 Hz control (0.025 s x 4), 30 s episodes that only truncate. Twelve thrusters
(``robots/spacecraft.py``) take ``clamp(a, 0, 1)``; the degradation ``thruster_failure`` turns off
the co-located off-axis triple 0-2. The disturbance wrench acts in the body frame and the ``state``
observation holds the previous action ``a_{t-1}``, as in SRB (``observed_action="current"`` gives
``a_t`` instead, which makes the action-rate terms a function of observation and action).

The target walks at 10-40 cm/s (steps of 2-8 cm every 0.2 s) and its orientation turns toward its
direction of travel. Progress scores the pose, as the paper's target pose: ``P = exp(-d^2 / (2 * 0.5^2))
* exp(-theta^2 / (2 * 0.5^2))`` per step for the distance ``d`` [m] and the angle ``theta`` [rad] to the
target, and the episode scores its mean. Coasting (zero action) and uniform random action score
about 0.003 and a tracking controller about 0.9 (``python -m experiments.task_baselines``).
``track_attitude=False`` and ``target_step=(0.005, 0.02)`` give the earlier, position-only task with a
target drifting at 2.5-10 cm/s, on which the thruster failure barely hurts a learned agent
(``docs/tasks/orbital_navigation.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

from .. import rewards
from ..degradation import ActuatorFailure, Degradation
from ..geometry import quat_between, quat_from_rpy, rot6d
from ..randomization import Randomization
from ..robots import spacecraft
from ..task import Sim, Task, TaskConfig
from ..validation import check_real

REWARD_NORMALISER = 52.0
PRECISION_SCALE = 0.5
"""Metres: the width of the precision/progress Gaussian."""
STATION_KEEPING_SCALE = 0.3
OBSERVED_ACTIONS = {"previous": 0, "current": 1}
"""Values of ``OrbitalNavigationConfig.observed_action`` and the kernel flag each maps to."""
MARKER_OFFSET = wp.constant(1)
"""Body index of the target marker relative to the spacecraft (root) body of its world."""


@dataclass(frozen=True)
class OrbitalNavigationConfig(TaskConfig):
    """Timing, thrust, target walk and reset ranges of ``OrbitalNavigation-v0``.

    Attributes:
        thrust: newtons per thruster at full command.
        target_interval: seconds between steps of the target's random walk.
        target_bound: the walk is reflected at +-this many metres per axis.
        target_step: range of the walk's step length, metres.
        reset_position: start position in U(-x, x) metres per axis; orientation is uniform in rpy.
        reset_velocity: start velocity in U(-v, v) m/s per axis.
        reset_angular_velocity: start angular velocity in U(-w, w) rad/s per axis.
        observed_action: ``"previous"`` (SRB): the ``state`` observation holds ``a_{t-1}``, the action
            before the one just applied; ``"current"``: it holds ``a_t``, the action just applied.
        track_attitude: score the pose, not the position only: progress and the reward's precision
            terms are multiplied by ``exp(-theta^2 / (2 * attitude_scale^2))`` for the angle ``theta``
            [rad] between the craft's and the target's orientation (the paper tracks a target pose).
        attitude_scale: radians, the width of that attitude Gaussian.
    """

    physics_dt: float = 0.025
    decimation: int = 4
    episode_steps: int = 300
    substeps: int = 1
    thrust: float = spacecraft.THRUST
    target_interval: float = 0.2
    target_bound: float = 4.0
    target_step: tuple[float, float] = (0.02, 0.08)
    reset_position: float = 0.1
    reset_velocity: float = 0.05
    reset_angular_velocity: float = math.radians(5.0)
    observed_action: str = "previous"
    track_attitude: bool = True
    attitude_scale: float = 0.5

    def validate(self) -> None:
        super().validate()
        check_real(f"{type(self).__qualname__}.attitude_scale", self.attitude_scale, low=0.0, low_open=True)
        if self.observed_action not in OBSERVED_ACTIONS:
            raise ValueError(f"observed_action must be one of {sorted(OBSERVED_ACTIONS)}, got {self.observed_action!r}")


@wp.kernel
def _target_walk_kernel(
    rng: wp.array[wp.uint32], steps_per_move: int, bound: float, step_range: wp.vec2,
    counter: wp.array[wp.int32],
    position: wp.array[wp.vec3], direction: wp.array[wp.vec3], step: wp.array[float],
    rotation: wp.array[wp.quat],
    root_body: wp.array[wp.int32], body_q: wp.array[wp.transform],
):
    w = wp.tid()
    n = counter[w] + 1
    if n < steps_per_move:
        counter[w] = n
        return
    counter[w] = 0
    s = rng[w]
    noise = wp.vec3(wp.randn(s), wp.randn(s), wp.randn(s))
    v = wp.normalize(0.98 * direction[w] + 0.02 * noise)
    length = 0.95 * step[w] + 0.05 * wp.lerp(step_range[0], step_range[1], wp.randf(s))
    p = position[w] + v * length
    for i in range(3):  # reflect at the walls
        if p[i] > bound:
            p[i] = 2.0 * bound - p[i]
            v[i] = -v[i]
        elif p[i] < -bound:
            p[i] = -2.0 * bound - p[i]
            v[i] = -v[i]
    position[w] = p
    direction[w] = v
    step[w] = length
    toward = quat_between(wp.vec3(1.0, 0.0, 0.0), v)
    q = wp.normalize(wp.quat_slerp(rotation[w], toward, 0.1))
    rotation[w] = q
    body_q[root_body[w] + MARKER_OFFSET] = wp.transform(p, q)
    rng[w] = s


@wp.func
def orbital_progress(distance: float):
    """``P = exp(-d^2 / (2 * 0.5^2))`` for the distance ``d`` [m] to the target."""
    return wp.exp(-distance * distance / (2.0 * PRECISION_SCALE * PRECISION_SCALE))


@wp.func
def attitude_precision(rot: wp.quat, target: wp.quat, scale: float):
    """``exp(-theta^2 / (2 * scale^2))`` for the angle ``theta`` [rad] from orientation ``rot`` to ``target``."""
    relative = wp.quat_inverse(rot) * target
    theta = 2.0 * wp.acos(wp.min(wp.abs(relative[3]), 1.0))
    return wp.exp(-theta * theta / (2.0 * scale * scale))


@wp.func
def orbital_reward(rate: float, magnitude: float, angular_speed: float, distance: float, speed: float,
                   attitude: float):
    """Sum of SRB's eight terms (unnormalised) from the mean squared action change and action, |omega|, d,
    |v|; ``attitude`` (1 when the attitude is not tracked) multiplies the position precision ``p``."""
    p = orbital_progress(distance) * attitude
    r = rewards.log_cosh(rate, -4.0, 8.0)
    r += rewards.log_cosh(magnitude, -1.0, 4.0)
    r += rewards.log_cosh(angular_speed, -2.0, 8.0)
    r += rewards.linear(distance * distance, -1.0, 8.0)
    r += rewards.log_cosh(p * speed, -4.0, 8.0)
    r += rewards.hyperbolic(distance, 4.0, 2.0)
    r += rewards.scaled(p, 8.0, 8.0)
    r += rewards.scaled(p * wp.exp(-rate / (2.0 * STATION_KEEPING_SCALE * STATION_KEEPING_SCALE)), 8.0, 8.0)
    return r


@wp.kernel
def _evaluate_kernel(
    root_body: wp.array[wp.int32], body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
    gravity: wp.array[wp.vec3], control_dt: float,
    actions: wp.array2d[float], last_actions: wp.array2d[float],
    target_position: wp.array[wp.vec3], target_rotation: wp.array[wp.quat], attitude_scale: float,
    prev_velocity: wp.array[wp.vec3], imu_acceleration: wp.array[wp.vec3], observe_current: int,
    observed_actions: wp.array2d[float],
    reward: wp.array[float], progress: wp.array[float], terminated: wp.array[wp.bool],
):
    w = wp.tid()
    b = root_body[w]
    X = body_q[b]
    v = wp.spatial_top(body_qd[b])
    omega = wp.spatial_bottom(body_qd[b])
    rot = wp.transform_get_rotation(X)
    # IMU: specific force (acceleration minus gravity) in the body frame
    imu_acceleration[w] = wp.quat_rotate_inv(rot, (v - prev_velocity[w]) / control_dt - gravity[w])
    prev_velocity[w] = v

    n = actions.shape[1]
    rate = float(0.0)
    magnitude = float(0.0)
    for i in range(n):
        a = actions[w, i]
        da = a - last_actions[w, i]
        rate += da * da
        magnitude += a * a
        observed_actions[w, i] = wp.where(observe_current != 0, a, last_actions[w, i])
    rate = rate / float(n)
    magnitude = magnitude / float(n)
    d = wp.length(target_position[w] - wp.transform_get_translation(X))
    attitude = float(1.0)
    if attitude_scale > 0.0:
        attitude = attitude_precision(rot, target_rotation[w], attitude_scale)
    reward[w] = orbital_reward(rate, magnitude, wp.length(omega), d, wp.length(v), attitude) / REWARD_NORMALISER
    progress[w] = orbital_progress(d) * attitude
    terminated[w] = False


@wp.kernel
def _observe_kernel(
    root_body: wp.array[wp.int32], body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
    observed_actions: wp.array2d[float],
    target_position: wp.array[wp.vec3], target_rotation: wp.array[wp.quat],
    imu_acceleration: wp.array[wp.vec3],
    state_obs: wp.array2d[float], proprio_obs: wp.array2d[float],
):
    w = wp.tid()
    b = root_body[w]
    X = body_q[b]
    rot = wp.transform_get_rotation(X)
    v = wp.quat_rotate_inv(rot, wp.spatial_top(body_qd[b]))
    omega = wp.quat_rotate_inv(rot, wp.spatial_bottom(body_qd[b]))
    to_target = wp.quat_rotate_inv(rot, target_position[w] - wp.transform_get_translation(X))
    body_r6 = rot6d(rot)
    rel_r6 = rot6d(wp.quat_inverse(rot) * target_rotation[w])
    n = observed_actions.shape[1]
    for i in range(n):
        state_obs[w, i] = observed_actions[w, i]
    for i in range(6):
        state_obs[w, n + i] = body_r6[i]
        state_obs[w, n + 15 + i] = rel_r6[i]
    for i in range(3):
        state_obs[w, n + 6 + i] = v[i]
        state_obs[w, n + 9 + i] = omega[i]
        state_obs[w, n + 12 + i] = to_target[i]
        proprio_obs[w, i] = imu_acceleration[w][i]
        proprio_obs[w, 3 + i] = omega[i]


@wp.kernel
def _reset_kernel(
    mask: wp.array[wp.bool], rng: wp.array[wp.uint32], root_body: wp.array[wp.int32],
    max_position: float, max_velocity: float, max_angular_velocity: float, step_range: wp.vec2,
    body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
    prev_velocity: wp.array[wp.vec3], imu_acceleration: wp.array[wp.vec3],
    counter: wp.array[wp.int32], target_position: wp.array[wp.vec3], target_direction: wp.array[wp.vec3],
    target_step: wp.array[float], target_rotation: wp.array[wp.quat], observed_actions: wp.array2d[float],
):
    w = wp.tid()
    if not mask[w]:
        return
    for i in range(observed_actions.shape[1]):
        observed_actions[w, i] = 0.0
    s = rng[w]
    b = root_body[w]
    p = wp.vec3(wp.randf(s, -max_position, max_position), wp.randf(s, -max_position, max_position),
                wp.randf(s, -max_position, max_position))
    q = quat_from_rpy(wp.randf(s, -wp.pi, wp.pi), wp.randf(s, -wp.pi, wp.pi), wp.randf(s, -wp.pi, wp.pi))
    v = wp.vec3(wp.randf(s, -max_velocity, max_velocity), wp.randf(s, -max_velocity, max_velocity),
                wp.randf(s, -max_velocity, max_velocity))
    omega = wp.vec3(wp.randf(s, -max_angular_velocity, max_angular_velocity),
                    wp.randf(s, -max_angular_velocity, max_angular_velocity),
                    wp.randf(s, -max_angular_velocity, max_angular_velocity))
    body_q[b] = wp.transform(p, q)
    body_qd[b] = wp.spatial_vector(v, omega)
    prev_velocity[w] = v
    imu_acceleration[w] = wp.vec3()
    counter[w] = 0
    target_position[w] = wp.vec3()
    target_rotation[w] = wp.quat_identity()
    body_q[b + MARKER_OFFSET] = wp.transform_identity()
    target_direction[w] = wp.normalize(wp.vec3(wp.randn(s), wp.randn(s), wp.randn(s)))
    target_step[w] = wp.randf(s, step_range[0], step_range[1])
    rng[w] = s


class OrbitalNavigation(Task):
    """Fly a 12-thruster spacecraft to a target that random-walks within +-4 m, in zero gravity."""

    task_id = "OrbitalNavigation-v0"
    Config = OrbitalNavigationConfig
    action_dim = spacecraft.NUM_THRUSTERS
    observation_sizes = {"state": spacecraft.NUM_THRUSTERS + 21, "proprio": 6}
    gravity = (0.0, 0.0, 0.0)
    root_body = 0
    degradations = {
        "thruster_failure": ActuatorFailure(
            name="thruster_failure",
            description="the three co-located off-axis thrusters 0-2 produce no force",
            actuators=(0, 1, 2), mode="off"),
    }
    default_randomization = Randomization(
        gravity_scale=None, gravity_tilt_deg=None, friction=None,
        wrench_interval=(5.0, 20.0), wrench_force=(0.5, 0.5, 0.5), wrench_torque=(0.005, 0.005, 0.005),
    )
    config: OrbitalNavigationConfig

    def build_template(self, builder: newton.ModelBuilder) -> None:
        spacecraft.add_spacecraft(builder)
        spacecraft.add_target_marker(builder)

    def create_solver(self, model: newton.Model) -> newton.solvers.SolverBase:
        return newton.solvers.SolverSemiImplicit(model, angular_damping=0.0)

    def setup(self, sim: Sim) -> None:
        super().setup(sim)
        W, dev = self.num_worlds, sim.device
        self.health = wp.ones((W, spacecraft.NUM_THRUSTERS), dtype=float, device=dev)
        """(W, 12) thruster multipliers: 0 for a failed thruster."""
        self.thruster_positions = wp.array(spacecraft.THRUSTER_POSITIONS, dtype=wp.vec3, device=dev)
        self.thruster_exhausts = wp.array(spacecraft.THRUSTER_EXHAUSTS, dtype=wp.vec3, device=dev)
        self.thrust_wrench = wp.zeros(W, dtype=wp.spatial_vector, device=dev)
        self.observed_actions = wp.zeros((W, spacecraft.NUM_THRUSTERS), dtype=float, device=dev)
        """(W, 12) the action the ``state`` observation shows (``config.observed_action``)."""
        self.prev_velocity = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.imu_acceleration = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.walk_counter = wp.zeros(W, dtype=wp.int32, device=dev)
        self.target_position = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.target_direction = wp.zeros(W, dtype=wp.vec3, device=dev)
        self.target_step = wp.zeros(W, dtype=float, device=dev)
        self.target_rotation = wp.array(np.tile([0.0, 0.0, 0.0, 1.0], (W, 1)), dtype=wp.quat, device=dev)
        self.steps_per_move = max(1, round(self.config.target_interval / self.config.control_dt))

    def apply_actions(self) -> None:
        wp.launch(spacecraft.thruster_wrench_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.actions, self.health, self.thruster_positions, self.thruster_exhausts, self.config.thrust,
            self.root_bodies, self.sim.model.body_com,
        ], outputs=[self.thrust_wrench])

    def pre_substep(self, state: newton.State) -> None:
        wp.launch(spacecraft.apply_body_wrench_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.root_bodies, state.body_q, self.thrust_wrench, self.randomizer.wrench,
        ], outputs=[state.body_f])

    def post_physics(self) -> None:
        wp.launch(_target_walk_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.rng, self.steps_per_move, self.config.target_bound, wp.vec2(*self.config.target_step),
            self.walk_counter, self.target_position, self.target_direction, self.target_step, self.target_rotation,
            self.root_bodies, self.sim.state.body_q,
        ])

    def evaluate(self) -> None:
        s = self.sim.state
        wp.launch(_evaluate_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.root_bodies, s.body_q, s.body_qd, self.sim.model.gravity, self.config.control_dt,
            self.actions, self.last_actions, self.target_position, self.target_rotation,
            self.config.attitude_scale if self.config.track_attitude else 0.0, self.prev_velocity,
            self.imu_acceleration, OBSERVED_ACTIONS[self.config.observed_action],
        ], outputs=[self.observed_actions, self.reward, self.progress, self.terminated])

    def observe(self) -> None:
        s = self.sim.state
        wp.launch(_observe_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            self.root_bodies, s.body_q, s.body_qd, self.observed_actions, self.target_position, self.target_rotation,
            self.imu_acceleration,
        ], outputs=[self.obs["state"], self.obs["proprio"]])

    def reset_worlds(self, mask: wp.array) -> None:
        c = self.config
        s = self.sim.state
        wp.launch(_reset_kernel, dim=self.num_worlds, device=self.sim.device, inputs=[
            mask, self.rng, self.root_bodies, c.reset_position, c.reset_velocity, c.reset_angular_velocity,
            wp.vec2(*c.target_step), s.body_q, s.body_qd, self.prev_velocity, self.imu_acceleration,
            self.walk_counter, self.target_position, self.target_direction, self.target_step, self.target_rotation,
            self.observed_actions,
        ])

    def apply_degradation(self, degradation: Degradation | None, worlds: np.ndarray) -> None:
        health = self.health.numpy()
        health[worlds] = 1.0
        if degradation is not None:
            health[np.ix_(worlds, degradation.actuators)] = 0.0
        self.health.assign(health)

    def camera(self, world: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Look at the midpoint of spacecraft and target, from far enough to see both."""
        body_q = self.sim.state.body_q.numpy()
        root = int(self.root_bodies.numpy()[world])
        craft, target = body_q[root, :3], body_q[root + MARKER_OFFSET, :3]
        centre = 0.5 * (craft + target)
        distance = 1.2 + 1.2 * float(np.linalg.norm(craft - target))
        eye = centre + distance * np.array([0.64, -0.64, 0.42])
        return tuple(eye.tolist()), tuple(centre.tolist())
