"""``NewtonVecEnv``: many worlds of one Newton model as a Stable-Baselines3 ``VecEnv``.

All per-world work runs on the simulation device; one env step (actions, physics substeps,
events, rewards, observations, automatic reset of the worlds that ended) is one Warp graph
replay. The public ``step``/``reset`` speak numpy, as SB3 expects; ``step_torch``/``reset_torch``
return torch tensors on the simulation device without host synchronisation.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable, Sequence
from contextlib import contextmanager
from typing import Any

import gymnasium as gym
import newton
import numpy as np
import torch
import warp as wp
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .camera import IMAGE_KEY, WorldCamera, check_camera, rgb_view
from .degradation import Degradation, resolve_degradation
from .randomization import check_seed, resolve_randomization
from .registry import TASKS, get_task_class
from .task import Sim, Task
from .validation import check_bool, check_int

TorchObs = dict[str, torch.Tensor]


@wp.kernel
def _check_finite_kernel(obs: wp.array2d[float], first: int, diverged: wp.array[wp.bool]):
    """Mark the worlds whose observation row holds NaN or inf (``first``: this key starts the step)."""
    w = wp.tid()
    bad = first == 0 and diverged[w]
    for i in range(obs.shape[1]):
        bad = bad or not wp.isfinite(obs[w, i])
    diverged[w] = bad


@wp.kernel
def _end_step_kernel(
    reward: wp.array[float], progress: wp.array[float], terminated: wp.array[wp.bool],
    actions: wp.array2d[float], episode_steps: int, final_progress_only: int,
    ep_length: wp.array[wp.int32], ep_return: wp.array[float], ep_progress: wp.array[float],
    truncated: wp.array[wp.bool], done: wp.array[wp.bool],
    final_return: wp.array[float], final_length: wp.array[wp.int32], final_progress: wp.array[float],
    last_actions: wp.array2d[float], diverged: wp.array[wp.bool], last_progress: wp.array[float],
):
    w = wp.tid()
    lost = diverged[w] or not wp.isfinite(reward[w]) or not wp.isfinite(progress[w])
    diverged[w] = lost
    if lost:  # the physics blew up: end the episode as truncated, with what it had before this step
        reward[w] = 0.0
        progress[w] = last_progress[w]
        terminated[w] = False
    last_progress[w] = progress[w]
    length = ep_length[w] + 1
    ret = ep_return[w] + reward[w]
    prog = ep_progress[w] + progress[w]
    ep_length[w] = length
    ep_return[w] = ret
    ep_progress[w] = prog
    ended = terminated[w] or length >= episode_steps or lost
    truncated[w] = ended and not terminated[w]
    done[w] = ended
    if ended:
        final_return[w] = ret
        final_length[w] = length
        final_progress[w] = wp.where(final_progress_only != 0, progress[w], prog / float(length))
    for i in range(actions.shape[1]):
        last_actions[w, i] = actions[w, i]


@wp.kernel
def _begin_episode_kernel(mask: wp.array[wp.bool], ep_length: wp.array[wp.int32], ep_return: wp.array[float],
                          ep_progress: wp.array[float], last_progress: wp.array[float],
                          last_actions: wp.array2d[float]):
    w = wp.tid()
    if not mask[w]:
        return
    ep_length[w] = 0
    ep_return[w] = 0.0
    ep_progress[w] = 0.0
    last_progress[w] = 0.0
    for i in range(last_actions.shape[1]):
        last_actions[w, i] = 0.0


@wp.kernel
def _solver_mask_kernel(mask: wp.array[wp.bool], solver_mask: wp.array[wp.bool]):
    w = wp.tid()
    solver_mask[w] = mask[w]


@wp.kernel
def _copy_rows_kernel(src: wp.array2d[float], dst: wp.array2d[float]):
    w, i = wp.tid()
    dst[w, i] = src[w, i]


@wp.kernel
def _copy_finite_rows_kernel(src: wp.array2d[float], diverged: wp.array[wp.bool], dst: wp.array2d[float]):
    w, i = wp.tid()
    if not diverged[w]:
        dst[w, i] = src[w, i]


def default_device() -> str:
    """``"cuda"`` when Warp sees a GPU, else ``"cpu"``."""
    return "cuda" if wp.get_cuda_device_count() > 0 else "cpu"


def resolve_device(device: str | torch.device | wp.context.Device | None) -> wp.context.Device:
    """The Warp device for ``make_vec_env``'s ``device`` argument (``None``: :func:`default_device`)."""
    if device is None:
        device = default_device()
    if isinstance(device, wp.Device):
        return device
    if not isinstance(device, (str, torch.device)):
        raise TypeError(f"device must be a str, a torch.device or None, got {device!r}")
    try:
        return wp.get_device(str(device))
    except (RuntimeError, ValueError) as error:
        available = ", ".join(repr(d.alias) for d in wp.get_devices())
        raise ValueError(f"device must be one of {available} (or 'cuda' when a GPU is visible), "
                         f"got {device!r}: {error}") from None


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if it is ``None`` or ``"rgb_array"``."""
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
    return render_mode


MAX_WORLDS = 2**20
"""The most worlds one env builds (about a million): far above what a GPU steps usefully (thousands
to tens of thousands), and a bound that stops a typo such as 10**7 before it fills the memory."""


def check_action_values(actions: np.ndarray) -> None:
    """Raise ``ValueError`` unless every action is finite and inside the tasks' ``Box(-1, 1)``:
    nothing is clipped, so a command outside the box is a bug of the caller, not a stronger command."""
    if not np.isfinite(actions).all():
        raise ValueError("actions contain NaN or inf")
    if (np.abs(actions) > 1.0).any():
        raise ValueError(f"action out of the action space [-1, 1]: values from {actions.min():.6g} to "
                         f"{actions.max():.6g} (clip them, or scale them into the box)")


class NewtonVecEnv(VecEnv):
    """A :class:`~newton_tasks.task.Task` simulated in ``task.num_worlds`` worlds, as an SB3 ``VecEnv``.

    Args:
        task: the task (not yet set up); the env builds its model and solver.
        degradation: name of a failure mode of the task applied to every world, or ``None``.
        render_mode: ``"rgb_array"`` or ``None``.
        capture_graph: record one env step in a Warp graph (CUDA graph on GPU, replay on CPU).
        camera: ``(width, height)``: add an ``"image"`` observation, each world rendered on the
            simulation device from the task's camera as placed at build (:mod:`newton_tasks.camera`),
            (height, width, 3) uint8; ``None``: none.

    After :meth:`close` (:attr:`closed`), stepping, resetting, rendering and degrading raise ``RuntimeError``.
    """

    def __init__(self, task: Task, degradation: str | Degradation | None = None, render_mode: str | None = None,
                 capture_graph: bool = True, camera: tuple[int, int] | None = None):
        if not isinstance(task, Task):
            raise TypeError(f"task must be a newton_tasks.Task, got {task!r}")
        degradation = resolve_degradation(task.degradations, degradation, task.task_id)
        self.render_mode = check_render_mode(render_mode)
        capture_graph = check_bool("capture_graph", capture_graph)
        camera = check_camera(camera)
        if camera is not None and IMAGE_KEY in task.observation_sizes:
            raise ValueError(f"{task.task_id} already observes {IMAGE_KEY!r}; it cannot add a camera observation")
        self.closed = False
        self.task = task
        self.render_world = 0
        self.sim_device = wp.get_device(task.device)
        self.device = torch.device(wp.device_to_torch(self.sim_device))
        self._build()
        W = task.num_worlds
        observation_space = gym.spaces.Dict({
            k: gym.spaces.Box(-np.inf, np.inf, (n,), np.float32) for k, n in task.observation_sizes.items()
        })
        self._camera = None
        if camera is not None:
            self._camera = WorldCamera(self.model, [task.camera(w) for w in range(W)], *camera)
            observation_space[IMAGE_KEY] = gym.spaces.Box(0, 255, (camera[1], camera[0], 3), np.uint8)
        action_space = gym.spaces.Box(-1.0, 1.0, (task.action_dim,), np.float32)
        super().__init__(W, observation_space, action_space)
        self._allocate_buffers()
        self._renderer = None
        self._infos: list[dict[str, Any]] = [{} for _ in range(W)]
        self._ended_last_step = np.zeros(W, dtype=bool)
        self._pending_actions: np.ndarray | None = None
        self._t_start = time.time()
        self._graph = None
        self._world_degradations: list[Degradation | None] = [None] * W
        self.set_degradation(degradation)
        if capture_graph:
            self._capture()

    # ---------------------------------------------------------------- construction
    def _build(self) -> None:
        task = self.task
        template = task.create_builder()
        task.build_template(template)
        scene = task.create_builder()
        scene.replicate(template, copy_count=task.num_worlds)
        task.build_scene(scene)
        model = scene.finalize(device=self.sim_device)
        solver = task.create_solver(model)
        self._state = model.state()
        self._scratch = model.state()
        control = model.control()
        newton.eval_fk(model, model.joint_q, model.joint_qd, self._state)
        self._pipeline = None
        contacts = None
        if task.uses_collision_pipeline:
            self._pipeline = newton.CollisionPipeline(model)
            contacts = self._pipeline.contacts()
        self.model = model
        task.setup(Sim(model=model, solver=solver, state=self._state, control=control, contacts=contacts,
                       num_worlds=task.num_worlds, device=self.sim_device))

    def _allocate_buffers(self) -> None:
        W, dev = self.num_envs, self.sim_device
        self._all = wp.full(W, True, dtype=wp.bool, device=dev)
        self._no_world = wp.zeros(W, dtype=wp.bool, device=dev)
        self._solver_mask = wp.zeros(W + 1, dtype=wp.bool, device=dev)  # Newton's: the last entry is world -1
        self._ep_length = wp.zeros(W, dtype=wp.int32, device=dev)
        self._ep_return = wp.zeros(W, dtype=float, device=dev)
        self._ep_progress = wp.zeros(W, dtype=float, device=dev)
        self._truncated = wp.zeros(W, dtype=wp.bool, device=dev)
        self._done = wp.zeros(W, dtype=wp.bool, device=dev)
        self._final_return = wp.zeros(W, dtype=float, device=dev)
        self._final_length = wp.zeros(W, dtype=wp.int32, device=dev)
        self._final_progress = wp.zeros(W, dtype=float, device=dev)
        self._last_progress = wp.zeros(W, dtype=float, device=dev)
        self._diverged = wp.zeros(W, dtype=wp.bool, device=dev)
        self._terminal_obs = {k: wp.zeros_like(v) for k, v in self.task.obs.items()}
        t = wp.to_torch
        self._actions_t = t(self.task.actions)
        self._obs_t = {k: t(v) for k, v in self.task.obs.items()}
        self._terminal_obs_t = {k: t(v) for k, v in self._terminal_obs.items()}
        self._reward_t, self._progress_t = t(self.task.reward), t(self.task.progress)
        self._terminated_t, self._truncated_t, self._done_t = t(self.task.terminated), t(self._truncated), t(self._done)
        self._diverged_t = t(self._diverged)
        self._final_t = {"r": t(self._final_return), "l": t(self._final_length), "progress": t(self._final_progress)}
        if self._camera is not None:
            self._terminal_image = wp.zeros_like(self._camera.color)
            self._obs_t[IMAGE_KEY] = rgb_view(self._camera.color)
            self._terminal_obs_t[IMAGE_KEY] = rgb_view(self._terminal_image)

    def _capture(self) -> None:
        """Warm up (compiles and loads every kernel), record one env step, then restore the seed."""
        self._reset_device(self._all)
        self._step_device()
        with self._ordered_with_torch(), wp.ScopedCapture(device=self.sim_device) as capture:
            self._step_device()
        self._graph = capture.graph
        self.task.reseed(self.task.seed)

    # ---------------------------------------------------------------- device work
    def _simulate(self) -> None:
        task, sim = self.task, self.task.sim
        dt = task.config.solver_dt
        state, scratch = self._state, self._scratch
        for _ in range(task.config.solver_steps):
            task.pre_substep(state)
            if self._pipeline is not None:
                self._pipeline.collide(state, sim.contacts)
            sim.solver.step(state, scratch, sim.control, sim.contacts, dt)
            state, scratch = scratch, state
        if state is not self._state:  # odd number of solver steps: graph replays must start from self._state
            self._state.assign(state)

    def _reset_device(self, mask: wp.array) -> None:
        self.task.reset(mask)
        # The solver's own buffers (MuJoCo's warm start, activations) would carry a diverged world's
        # NaNs into its next episode; the task has written the joint state, so reset nothing else.
        wp.launch(_solver_mask_kernel, dim=self.num_envs, device=self.sim_device, inputs=[mask, self._solver_mask])
        self.task.sim.solver.reset(self._state, self._solver_mask, newton.StateFlags.NONE)
        wp.launch(_begin_episode_kernel, dim=self.num_envs, device=self.sim_device,
                  inputs=[mask, self._ep_length, self._ep_return, self._ep_progress, self._last_progress,
                          self.task.last_actions])
        self.task.observe()
        if self._camera is not None:
            self._camera.render(self._state, mask)

    def _step_device(self) -> None:
        """One env step on the device: everything but the solver notification that MuJoCo resets need.

        A world whose observation, reward or progress turns NaN or inf (its physics diverged) ends
        the step truncated, with reward 0, its previous progress and, as its terminal observation,
        the observation it acted on; it is reset like any other world that ended.
        """
        task = self.task
        for k, v in task.obs.items():  # the observation acted on: a diverged world's last finite one
            wp.launch(_copy_rows_kernel, dim=v.shape, device=self.sim_device, inputs=[v, self._terminal_obs[k]])
        if self._camera is not None:
            self._camera.copy_into(self._terminal_image, self._no_world)
        task.randomizer.step(self._state)
        task.apply_actions()
        self._simulate()
        task.post_physics()
        task.evaluate()
        task.observe()
        for i, v in enumerate(task.obs.values()):
            wp.launch(_check_finite_kernel, dim=self.num_envs, device=self.sim_device,
                      inputs=[v, int(i == 0), self._diverged])
        wp.launch(_end_step_kernel, dim=self.num_envs, device=self.sim_device, inputs=[
            task.reward, task.progress, task.terminated, task.actions, task.config.episode_steps,
            int(task.episode_progress == "final"),
            self._ep_length, self._ep_return, self._ep_progress,
            self._truncated, self._done, self._final_return, self._final_length, self._final_progress,
            task.last_actions, self._diverged, self._last_progress,
        ])
        for k, v in task.obs.items():
            wp.launch(_copy_finite_rows_kernel, dim=v.shape, device=self.sim_device,
                      inputs=[v, self._diverged, self._terminal_obs[k]])
        if self._camera is not None:  # the image after the step, before the worlds that ended reset
            self._camera.render(self._state, self._all)
            self._camera.copy_into(self._terminal_image, self._diverged)
        if not task.reset_notifies_solver:
            self._reset_device(self._done)

    def _run_step(self) -> None:
        with self._ordered_with_torch():
            if self._graph is not None:
                wp.capture_launch(self._graph)
            else:
                self._step_device()
            if self.task.reset_notifies_solver and bool(self._done.numpy().any()):  # synchronises the sim stream
                self._reset_device(self._done)
                self.task.sim.solver.notify_model_changed(self.task.randomization.model_flags)

    @contextmanager
    def _ordered_with_torch(self):
        """On CUDA, run the sim's stream after torch's current stream and torch's after it (no host sync)."""
        if not self.sim_device.is_cuda:
            yield
            return
        torch_stream = wp.stream_from_torch(torch.cuda.current_stream(self.device))
        sim_stream = wp.get_stream(self.sim_device)
        sim_stream.wait_stream(torch_stream)
        yield
        torch_stream.wait_stream(sim_stream)

    # ---------------------------------------------------------------- torch fast path
    def reset_torch(self) -> TorchObs:
        """Reset every world; observations as tensors on :attr:`device`."""
        self._check_open("reset")
        self._apply_pending_seed()
        with self._ordered_with_torch():
            self._reset_device(self._all)
            if self.task.reset_notifies_solver:
                self.task.sim.solver.notify_model_changed(self.task.randomization.model_flags)
        self._t_start = time.time()
        return {k: v.clone() for k, v in self._obs_t.items()}

    def step_torch(self, actions: torch.Tensor) -> tuple[TorchObs, torch.Tensor, torch.Tensor, torch.Tensor,
                                                         dict[str, Any]]:
        """One env step with torch tensors on :attr:`device`, auto-resetting the worlds that ended.

        Returns ``(obs, reward, terminated, truncated, info)``; ``obs`` is the first observation of
        the new episode in worlds that ended, whose last observation is in
        ``info["terminal_observation"]`` (full ``(W, ...)`` tensors, valid in those rows).
        ``info["progress"]`` is the (W,) task progress and ``info["episode"]`` holds (W,) tensors
        ``r``, ``l``, ``progress`` valid in the rows that ended; ``info["diverged"]`` (W,) marks the
        worlds whose physics diverged this step (ended as truncated). All returned tensors are copies.
        The check that ``actions`` are finite and inside the [-1, 1] box is one reduction (on GPU,
        the step's only host sync).
        """
        self._check_open("step_torch")
        if not isinstance(actions, torch.Tensor):
            raise TypeError(f"step_torch expects a torch.Tensor, got {type(actions).__name__}")
        self._check_action_shape(tuple(actions.shape))
        self._actions_t.copy_(actions)
        # One reduction: the excess over the box is NaN for NaN, inf for inf, > 0 outside [-1, 1].
        if not bool((self._actions_t.abs() - 1.0).clamp(min=0.0).sum() == 0.0):
            check_action_values(self._actions_t.cpu().numpy())
        self._run_step()
        info = {
            "terminal_observation": {k: v.clone() for k, v in self._terminal_obs_t.items()},
            "progress": self._progress_t.clone(),
            "episode": {k: v.clone() for k, v in self._final_t.items()},
            "diverged": self._diverged_t.clone(),
        }
        obs = {k: v.clone() for k, v in self._obs_t.items()}
        return obs, self._reward_t.clone(), self._terminated_t.clone(), self._truncated_t.clone(), info

    # ---------------------------------------------------------------- SB3 VecEnv
    def reset(self) -> dict[str, np.ndarray]:
        obs = self.reset_torch()
        self._ended_last_step[:] = True  # clears terminal entries of the previous episodes
        self._reset_seeds()
        self._reset_options()
        return {k: v.cpu().numpy() for k, v in obs.items()}

    def step_async(self, actions: np.ndarray) -> None:
        self._check_open("step")
        actions = np.asarray(actions, dtype=np.float32)
        self._check_action_shape(actions.shape)
        check_action_values(actions)
        self._pending_actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        self._check_open("step_wait")
        if self._pending_actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        self._actions_t.copy_(torch.from_numpy(self._pending_actions))
        self._pending_actions = None
        self._run_step()
        obs = {k: v.cpu().numpy().copy() for k, v in self._obs_t.items()}
        reward = self._reward_t.cpu().numpy().copy()
        done = self._done_t.cpu().numpy().copy()
        self._fill_infos(done)
        return obs, reward, done, self._infos

    def _fill_infos(self, done: np.ndarray) -> None:
        """Per-world infos, reusing the dicts: progress always, terminal entries only where an episode
        ended (``"diverged"``: True where its physics blew up, which also warns)."""
        infos = self._infos
        for w in np.flatnonzero(self._ended_last_step):
            for key in ("terminal_observation", "TimeLimit.truncated", "episode", "diverged"):
                infos[w].pop(key, None)
        for info, p in zip(infos, self._progress_t.cpu().numpy().tolist()):
            info["progress"] = p
        ended = np.flatnonzero(done)
        if ended.size:
            terminal = {k: v.cpu().numpy()[ended] for k, v in self._terminal_obs_t.items()}
            truncated = self._truncated_t.cpu().numpy()[ended].tolist()
            diverged = self._diverged_t.cpu().numpy()[ended].tolist()
            if any(diverged):
                lost = [w for w, d in zip(ended.tolist(), diverged) if d]
                warnings.warn(f"{self.task.task_id}: the physics of world(s) {lost} diverged (NaN or inf); "
                              "their episodes end truncated at the last finite observation and restart",
                              RuntimeWarning, stacklevel=3)
            final = {k: v.cpu().numpy()[ended].tolist() for k, v in self._final_t.items()}
            t = round(time.time() - self._t_start, 6)
            for j, w in enumerate(ended.tolist()):
                info = infos[w]
                info["terminal_observation"] = {k: v[j] for k, v in terminal.items()}
                info["TimeLimit.truncated"] = truncated[j]
                info["diverged"] = diverged[j]
                info["episode"] = {"r": final["r"][j], "l": final["l"][j], "t": t, "progress": final["progress"][j]}
        self._ended_last_step = done

    def _check_action_shape(self, shape: tuple[int, ...]) -> None:
        expected = (self.num_envs, self.task.action_dim)
        if tuple(shape) != expected:
            raise ValueError(f"actions must have shape {expected} (num_envs, action_dim), got {tuple(shape)}")

    def _apply_pending_seed(self) -> None:
        if self._seeds[0] is not None:
            self.task.reseed(int(self._seeds[0]))

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next :meth:`reset`: every world's random stream restarts from ``seed`` and its index."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1))
        seed = check_seed(seed)
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    # ---------------------------------------------------------------- degradations, attributes
    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per env step."""
        return self.task.config.control_dt

    @property
    def degradation(self) -> Degradation | None:
        """The failure mode of every world (``None``: all nominal).

        Raises:
            ValueError: the worlds differ (after a per-world :meth:`set_degradation`); read
                :attr:`world_degradations`.
        """
        first, *rest = self._world_degradations
        if any(d != first for d in rest):
            names = sorted({d.name if d else "nominal" for d in self._world_degradations})
            raise ValueError(f"the worlds have different degradations ({', '.join(names)}); "
                             "read world_degradations for each world's")
        return first

    @property
    def world_degradations(self) -> tuple[Degradation | None, ...]:
        """The failure mode of each world (``None``: nominal), ``num_envs`` entries."""
        return tuple(self._world_degradations)

    def set_degradation(self, name: str | Degradation | None, worlds: Iterable[int] | None = None) -> None:
        """Apply the task's failure mode ``name`` (``None``: nominal) to ``worlds`` (default: all), now;
        the other worlds keep theirs."""
        self._check_open("set_degradation")
        degradation = resolve_degradation(self.task.degradations, name, self.task.task_id)
        indices = self._indices(worlds)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[indices] = True
        self.task.apply_degradation(degradation, mask)
        for w in indices:
            self._world_degradations[w] = degradation

    def _indices(self, indices: VecEnvIndices | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            indices = [indices]
        indices = [check_int("world index", i) for i in indices]
        bad = [i for i in indices if not 0 <= i < self.num_envs]
        if bad:
            raise IndexError(f"world indices {bad} out of range for {self.num_envs} worlds")
        return indices

    def _owner(self, name: str) -> Any:
        for owner in (self, self.task, self.task.config):
            if hasattr(owner, name):
                return owner
        raise AttributeError(f"neither NewtonVecEnv nor {type(self.task).__name__} has an attribute {name!r}")

    def _require_all(self, indices: VecEnvIndices, what: str) -> list[int]:
        idx = self._indices(indices)
        if len(idx) != self.num_envs:
            raise ValueError(f"{what}: the worlds of a NewtonVecEnv share one task object; "
                             "pass indices=None (use set_degradation(name, worlds=...) for per-world failures)")
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self._owner(attr_name), attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._require_all(indices, f"set_attr({attr_name!r})")
        setattr(self._owner(attr_name), attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        idx = self._require_all(indices, f"env_method({method_name!r})")
        result = getattr(self._owner(method_name), method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    # ---------------------------------------------------------------- rendering, closing
    def render(self, mode: str | None = None) -> np.ndarray | None:
        """RGB image (H, W, 3) uint8 of world :attr:`render_world`."""
        self._check_open("render")
        world = check_int("render_world", self.render_world, low=0, high=self.num_envs - 1)
        mode = mode or self.render_mode
        if mode != "rgb_array":
            raise ValueError(f"NewtonVecEnv renders only 'rgb_array' (got {mode!r}); "
                             "create it with render_mode='rgb_array'")
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.model)
        eye, target = self.task.camera(world)
        return self._renderer.render(self._state, world, eye, target)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render("rgb_array")]

    def close(self) -> None:
        """Release the graph and renderer; the env refuses to step or reset afterwards (closing twice is fine)."""
        self._graph = None
        self._renderer = None
        self.closed = True

    def _check_open(self, what: str) -> None:
        if self.closed:
            raise RuntimeError(f"{what}() called on a closed NewtonVecEnv ({self.task.task_id}); make a new env")


def make_vec_env(task_id: str, num_envs: int = 1, device: str | torch.device | None = None,
                 degradation: str | None = None,
                 randomize: bool | dict | Any = True, seed: int | None = None, render_mode: str | None = None,
                 capture_graph: bool = True, camera: tuple[int, int] | None = None, **overrides) -> NewtonVecEnv:
    """Create ``num_envs`` worlds of task ``task_id`` as one :class:`NewtonVecEnv`.

    Args:
        task_id: a registered id, e.g. ``"OrbitalNavigation-v0"``.
        num_envs: number of parallel worlds, at most :data:`MAX_WORLDS`.
        device: ``"cpu"``, ``"cuda"``, ``"cuda:1"`` or a ``torch.device``; ``None`` picks CUDA when available.
        degradation: a failure mode of the task applied to every world, or ``None``.
        randomize: ``True`` (the task's default domain randomisation), ``False`` (nominal physics),
            a dict changing terms of the default, or a :class:`~newton_tasks.randomization.Randomization`.
        seed: seed of the per-world random streams (``None``: random).
        render_mode: ``"rgb_array"`` or ``None``.
        capture_graph: record each env step in a Warp graph (much faster; disable to debug kernels).
        camera: ``(width, height)`` of an ``"image"`` observation rendered on the device, or ``None``
            (see :class:`NewtonVecEnv`).
        **overrides: fields of the task's ``Config`` (e.g. ``episode_steps=100``).

    Raises:
        TypeError, ValueError: an argument, config field or randomisation term is invalid; every one
            is checked before anything is built, and the error names it, its value and the valid range.
    """
    if not isinstance(task_id, str):
        raise TypeError(f"task_id must be one of {sorted(TASKS)}, got {task_id!r}")
    task_cls = get_task_class(task_id)
    num_envs = check_int("num_envs", num_envs, low=1, high=MAX_WORLDS)
    sim_device = resolve_device(device)
    degradation = resolve_degradation(task_cls.degradations, degradation, task_id)
    randomization = resolve_randomization(randomize, task_cls.default_randomization)
    seed = int(np.random.randint(0, 2**31 - 1)) if seed is None else check_seed(seed)
    check_render_mode(render_mode)
    check_bool("capture_graph", capture_graph)
    check_camera(camera)
    config = task_cls.Config().replace(**overrides)
    task = task_cls(num_envs, sim_device, config, randomization, seed)
    return NewtonVecEnv(task, degradation=degradation, render_mode=render_mode, capture_graph=capture_graph,
                        camera=camera)
