"""The ``Task`` base class: what a robot task implements to run in :class:`~newton_tasks.NewtonVecEnv`.

A task describes one world (its robot, solver, timing, spaces) and computes actions -> control,
observations, rewards, progress, termination and per-world resets for all worlds at once, as
Warp kernels on device arrays shaped ``(num_worlds, ...)``. The env owns the model, states,
solver, graph capture, episode bookkeeping and the SB3 numpy boundary. See
``/work/briefs/task_interface.md`` for a step-by-step guide.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import newton
import numpy as np
import warp as wp

from .degradation import Degradation
from .randomization import DomainRandomizer, Randomization, check_seed, seed_rng
from .validation import check_dataclass_fields, check_int, check_real


@dataclass(frozen=True)
class TaskConfig:
    """Timing of a task; subclasses add their own tunables (all overridable from ``make_vec_env``).

    Every field is checked against its type hint when the config is made (or ``replace``d); subclasses
    add limits of their own fields by extending :meth:`validate`.

    Attributes:
        physics_dt: seconds per physics step.
        decimation: physics steps per control (env) step.
        substeps: solver steps per physics step (for stability; the solver steps ``physics_dt / substeps``).
        episode_steps: control steps after which an episode is truncated.
    """

    physics_dt: float
    decimation: int
    episode_steps: int
    substeps: int = 1

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``TypeError``/``ValueError`` naming the field, its value and the valid range if a field is invalid.

        Subclasses extend it (calling ``super().validate()`` first) to bound their own fields.
        """
        name = type(self).__qualname__
        check_real(f"{name}.physics_dt", self.physics_dt, low=0.0, low_open=True)
        check_int(f"{name}.decimation", self.decimation, low=1)
        check_int(f"{name}.episode_steps", self.episode_steps, low=1)
        check_int(f"{name}.substeps", self.substeps, low=1)
        check_dataclass_fields(self)

    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per env step."""
        return self.physics_dt * self.decimation

    @property
    def solver_dt(self) -> float:
        """Seconds per solver step."""
        return self.physics_dt / self.substeps

    @property
    def solver_steps(self) -> int:
        """Solver steps per env step."""
        return self.decimation * self.substeps

    def replace(self, **overrides) -> TaskConfig:
        """A copy with some fields changed; unknown names raise ``ValueError``."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for {type(self).__qualname__}; known: {sorted(known)}")
        return dataclasses.replace(self, **overrides)


@dataclass
class Sim:
    """The simulation objects an env shares with its task.

    ``state`` is the current state: the same object before and after every env step (the env swaps
    its substep buffers so that graph replays always start from it).
    """

    model: newton.Model
    solver: newton.solvers.SolverBase
    state: newton.State
    control: newton.Control
    contacts: newton.Contacts | None
    num_worlds: int
    device: wp.context.Device


@wp.kernel
def _apply_root_wrench_kernel(root_body: wp.array[wp.int32], wrench: wp.array[wp.spatial_vector],
                              body_f: wp.array[wp.spatial_vector]):
    w = wp.tid()
    body_f[root_body[w]] = wrench[w]


class Task(abc.ABC):
    """One robot task, simulated in ``num_worlds`` replicated worlds of one Newton model.

    Subclasses set the class attributes and implement the abstract methods. Every per-step method
    (``apply_actions``, ``pre_substep``, ``evaluate``, ``observe``, ``reset_worlds``) may only launch
    Warp kernels on fixed device arrays (no host reads, no allocation), so that the env can capture a
    whole env step in a graph.

    Buffers allocated by :meth:`setup` (all ``(num_worlds, ...)`` on the sim device):
        ``actions`` (W, action_dim) float32, the actions of this step, written by the env;
        ``last_actions`` (W, action_dim), the actions of the previous step during ``evaluate``, and of
        this step during ``observe`` (the env copies them in between; zero after a reset);
        ``obs[name]`` (W, size) float32 per observation key, written by ``observe``;
        ``reward``, ``progress`` (W,) float32 and ``terminated`` (W,) bool, written by ``evaluate``;
        ``rng`` (W,) uint32 random streams, advanced in place by ``wp.randf``.
    """

    task_id: ClassVar[str]
    """Registered id, e.g. ``"OrbitalNavigation-v0"``."""
    Config: ClassVar[type[TaskConfig]] = TaskConfig
    """The task's configuration dataclass, with the task's defaults."""
    action_dim: ClassVar[int]
    """Size of the ``Box(-1, 1, (action_dim,))`` action space."""
    observation_sizes: ClassVar[Mapping[str, int]]
    """Observation keys and their flat sizes (a ``Dict`` of float32 ``Box``es)."""
    gravity: ClassVar[tuple[float, float, float]] = (0.0, 0.0, -9.81)
    """Nominal gravity, m/s^2, z up."""
    root_body: ClassVar[int] = 0
    """Index, within one world, of the body that pushes and disturbance wrenches act on."""
    episode_progress: ClassVar[str] = "mean"
    """The episode's score in ``info["episode"]["progress"]``: ``"mean"`` of the per-step progress or its
    ``"final"`` value (for tasks whose progress accumulates, such as a bolt driven home)."""
    degradations: ClassVar[Mapping[str, Degradation]] = {}
    """Failure modes the task supports, by name."""
    default_randomization: ClassVar[Randomization] = Randomization()
    """Randomisation used when ``randomize=True``."""
    uses_collision_pipeline: ClassVar[bool] = False
    """Whether the env runs Newton's collision pipeline each substep (not for MuJoCo: it collides itself)."""
    reset_notifies_solver: ClassVar[bool] = False
    """Set for solvers that cache model parameters (MuJoCo): after a reset the env calls
    ``solver.notify_model_changed``, which cannot be captured, so resets run outside the graph."""

    def __init__(self, num_worlds: int, device: wp.context.Device, config: TaskConfig,
                 randomization: Randomization, seed: int):
        if not isinstance(config, self.Config):
            raise TypeError(f"config must be a {self.Config.__qualname__}, got {type(config).__qualname__}")
        if not isinstance(randomization, Randomization):
            raise TypeError(f"randomization must be a Randomization, got {type(randomization).__qualname__}")
        config.validate()
        if self.episode_progress not in ("mean", "final"):
            raise ValueError(f"{type(self).__name__}.episode_progress must be 'mean' or 'final', "
                             f"got {self.episode_progress!r}")
        self.num_worlds = check_int("num_worlds", num_worlds, low=1)
        self.device = device
        self.config = config
        self.randomization = randomization
        self.seed = check_seed(seed)
        self.sim: Sim

    # ---------------------------------------------------------------- build (once)
    def create_builder(self) -> newton.ModelBuilder:
        """A builder with this task's gravity and the solver's custom attributes registered."""
        return newton.ModelBuilder(gravity=self.gravity)

    @abc.abstractmethod
    def build_template(self, builder: newton.ModelBuilder) -> None:
        """Add one world's bodies, joints and shapes to ``builder`` (replicated ``num_worlds`` times)."""

    def build_scene(self, scene: newton.ModelBuilder) -> None:
        """Add content shared by every world (global world -1, e.g. terrain) after replication."""

    @abc.abstractmethod
    def create_solver(self, model: newton.Model) -> newton.solvers.SolverBase:
        """The solver for the finalised model."""

    def setup(self, sim: Sim) -> None:
        """Allocate the device buffers; subclasses call ``super().setup(sim)`` first, then add theirs."""
        self.sim = sim
        W, dev = self.num_worlds, sim.device
        self.actions = wp.zeros((W, self.action_dim), dtype=float, device=dev)
        self.last_actions = wp.zeros((W, self.action_dim), dtype=float, device=dev)
        self.obs = {k: wp.zeros((W, n), dtype=float, device=dev) for k, n in self.observation_sizes.items()}
        self.reward = wp.zeros(W, dtype=float, device=dev)
        self.progress = wp.zeros(W, dtype=float, device=dev)
        self.terminated = wp.zeros(W, dtype=wp.bool, device=dev)
        self.rng = seed_rng(W, self.seed, dev)
        starts = sim.model.body_world_start.numpy()[:W]
        self.root_bodies = wp.array((starts + self.root_body).astype(np.int32), dtype=wp.int32, device=dev)
        self.randomizer = DomainRandomizer(sim.model, self.randomization, self.rng, self.config.control_dt,
                                           self.root_bodies)

    def reseed(self, seed: int) -> None:
        """Restart every world's random stream from ``seed`` (takes effect from the next reset)."""
        self.seed = check_seed(seed)
        self.rng.assign(seed_rng(self.num_worlds, seed, self.sim.device))

    # ---------------------------------------------------------------- every env step (graph-capturable)
    @abc.abstractmethod
    def apply_actions(self) -> None:
        """Turn ``self.actions`` into controls (``sim.control``) or task buffers, once per env step."""

    def pre_substep(self, state: newton.State) -> None:
        """Before every solver step: write external forces into ``state.body_f``.

        The default applies the randomiser's push/wrench to the root body; tasks with their own force
        kernel (thrusters) override this and add ``self.randomizer.wrench`` themselves.
        """
        if self.randomizer.events_on:
            wp.launch(_apply_root_wrench_kernel, dim=self.num_worlds, device=self.sim.device,
                      inputs=[self.root_bodies, self.randomizer.wrench], outputs=[state.body_f])

    def post_physics(self) -> None:
        """After the solver steps and before ``evaluate`` (e.g. recover joint coordinates)."""

    @abc.abstractmethod
    def evaluate(self) -> None:
        """Write ``reward``, ``progress`` and ``terminated`` for all worlds, and advance task state
        (targets, filters, previous velocities). Called once per env step, after the physics."""

    @abc.abstractmethod
    def observe(self) -> None:
        """Write ``obs[name]`` for all worlds from the state and task buffers; no side effects
        (called after ``evaluate`` and again after a reset)."""

    def reset(self, mask: wp.array) -> None:
        """Reset the worlds where ``mask`` (W,) bool is set: randomise, then :meth:`reset_worlds`."""
        self.randomizer.resample(mask)
        self.reset_worlds(mask)

    @abc.abstractmethod
    def reset_worlds(self, mask: wp.array) -> None:
        """Give masked worlds a new initial state (pose, velocities, task buffers such as targets).

        Runs after the randomiser has resampled those worlds' physical parameters."""

    # ---------------------------------------------------------------- rare, host side
    def apply_degradation(self, degradation: Degradation | None, worlds: np.ndarray) -> None:
        """Apply ``degradation`` (``None``: nominal) to the worlds where ``worlds`` (W,) bool is set.

        Tasks that list degradations override this; it may edit model arrays and notify the solver.
        """
        if degradation is not None:
            raise NotImplementedError(f"{self.task_id} has no degradation {degradation.name!r}")

    def camera(self, world: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Camera eye and look-at point, world frame, for rendering ``world``."""
        return (2.5, -2.5, 1.8), (0.0, 0.0, 0.0)
