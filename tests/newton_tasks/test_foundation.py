"""The task-independent machinery on a minimal test task: randomisation terms, termination, resets."""

from __future__ import annotations

import math
from dataclasses import dataclass

import newton
import numpy as np
import pytest
import warp as wp

from newton_tasks import NewtonVecEnv, Randomization, Task, TaskConfig

NOMINAL_G = 9.81


@dataclass(frozen=True)
class DropConfig(TaskConfig):
    physics_dt: float = 0.01
    decimation: int = 2
    episode_steps: int = 50
    floor: float = -0.05


@wp.kernel
def _drop_evaluate(root: wp.array[wp.int32], body_q: wp.array[wp.transform], body_qd: wp.array[wp.spatial_vector],
                   floor: float, reward: wp.array[float], progress: wp.array[float], terminated: wp.array[wp.bool]):
    w = wp.tid()
    z = wp.transform_get_translation(body_q[root[w]])[2]
    reward[w] = wp.spatial_top(body_qd[root[w]])[2]
    progress[w] = wp.clamp(z / floor, 0.0, 1.0)
    terminated[w] = z < floor


@wp.kernel
def _drop_observe(root: wp.array[wp.int32], body_qd: wp.array[wp.spatial_vector], velocity: wp.array2d[float]):
    w = wp.tid()
    v = wp.spatial_top(body_qd[root[w]])
    for i in range(3):
        velocity[w, i] = v[i]


@wp.kernel
def _drop_reset(mask: wp.array[wp.bool], root: wp.array[wp.int32], body_q: wp.array[wp.transform],
                body_qd: wp.array[wp.spatial_vector]):
    w = wp.tid()
    if mask[w]:
        body_q[root[w]] = wp.transform_identity()
        body_qd[root[w]] = wp.spatial_vector()


class Drop(Task):
    """A box falls from rest; the episode terminates when it passes ``floor`` (actions have no effect)."""

    task_id = "Drop-test"
    Config = DropConfig
    action_dim = 1
    observation_sizes = {"velocity": 3}
    config: DropConfig

    def build_template(self, builder: newton.ModelBuilder) -> None:
        body = builder.add_link(label="box")
        cfg = newton.ModelBuilder.ShapeConfig(density=1000.0, has_shape_collision=False)
        builder.add_shape_box(body, hx=0.1, hy=0.1, hz=0.1, cfg=cfg)
        builder.add_shape_sphere(body, radius=0.05, cfg=cfg)

    def create_solver(self, model: newton.Model) -> newton.solvers.SolverBase:
        return newton.solvers.SolverSemiImplicit(model, angular_damping=0.0)

    def apply_actions(self) -> None:
        """Actions are ignored: the box only falls."""

    def evaluate(self) -> None:
        s = self.sim.state
        wp.launch(_drop_evaluate, dim=self.num_worlds, device=self.sim.device,
                  inputs=[self.root_bodies, s.body_q, s.body_qd, self.config.floor],
                  outputs=[self.reward, self.progress, self.terminated])

    def observe(self) -> None:
        wp.launch(_drop_observe, dim=self.num_worlds, device=self.sim.device,
                  inputs=[self.root_bodies, self.sim.state.body_qd], outputs=[self.obs["velocity"]])

    def reset_worlds(self, mask: wp.array) -> None:
        s = self.sim.state
        wp.launch(_drop_reset, dim=self.num_worlds, device=self.sim.device,
                  inputs=[mask, self.root_bodies, s.body_q, s.body_qd])


def make_drop(num_worlds: int, randomization: Randomization, seed: int = 0, **overrides) -> NewtonVecEnv:
    task = Drop(num_worlds, wp.get_device("cpu"), DropConfig().replace(**overrides), randomization, seed)
    return NewtonVecEnv(task)


FULL = Randomization(gravity_scale=(0.9, 1.1), gravity_tilt_deg=5.0, mass_scale=(0.8, 1.2), com_shift=0.01,
                     friction=(0.4, 1.0))


@pytest.fixture(scope="module")
def randomized():
    env = make_drop(64, FULL)
    env.reset()
    yield env
    env.close()


def test_gravity_magnitude_and_tilt_are_randomised_per_world(randomized):
    g = randomized.model.gravity.numpy()[:64]
    magnitude = np.linalg.norm(g, axis=1)
    tilt = np.degrees(np.arccos(-g[:, 2] / magnitude))
    assert magnitude.min() >= 0.9 * NOMINAL_G - 1e-4 and magnitude.max() <= 1.1 * NOMINAL_G + 1e-4
    assert tilt.max() <= 5.0 + 1e-3 and tilt.max() > 2.0
    assert np.unique(magnitude).size == 64


def test_masses_inertias_and_com_are_randomised_per_body(randomized):
    m = randomized.model
    nominal_mass = 1000.0 * (0.2**3 + 4.0 / 3.0 * math.pi * 0.05**3)
    scale = m.body_mass.numpy() / nominal_mass
    assert scale.min() >= 0.8 - 1e-5 and scale.max() <= 1.2 + 1e-5 and np.unique(scale).size == 64
    inertia = m.body_inertia.numpy()
    np.testing.assert_allclose(inertia / scale[:, None, None], np.broadcast_to(inertia[0] / scale[0], inertia.shape),
                               rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(m.body_inv_mass.numpy(), 1.0 / m.body_mass.numpy(), rtol=1e-6)
    com = m.body_com.numpy()
    assert np.abs(com).max() <= 0.01 + 1e-7 and np.abs(com).max() > 0.005


def test_friction_is_randomised_per_shape(randomized):
    mu = randomized.model.shape_material_mu.numpy()
    assert mu.shape == (128,) and mu.min() >= 0.4 and mu.max() <= 1.0 and np.unique(mu).size == 128


def test_parameters_are_resampled_at_reset(randomized):
    before = randomized.model.body_mass.numpy().copy()
    randomized.reset()
    assert np.all(randomized.model.body_mass.numpy() != before)


def test_randomisation_off_means_nominal():
    env = make_drop(8, Randomization.off())
    env.reset()
    m = env.model
    np.testing.assert_array_equal(m.gravity.numpy()[:8], np.tile(np.float32([0.0, 0.0, -NOMINAL_G]), (8, 1)))
    np.testing.assert_array_equal(m.body_mass.numpy(), m.body_mass.numpy()[0])
    np.testing.assert_array_equal(m.body_com.numpy(), 0.0)
    default_mu = newton.ModelBuilder.ShapeConfig().mu
    np.testing.assert_allclose(m.shape_material_mu.numpy(), default_mu)
    env.close()


def test_pushes_change_velocity_only_when_switched_on():
    pushes = Randomization.off().replace(push_interval=(0.04, 0.08), push_linear=(0.5, 0.5, 0.0))
    for randomization, expect_push in ((pushes, True), (Randomization.off(), False)):
        env = make_drop(8, randomization, episode_steps=20, floor=-100.0)
        env.reset()
        for _ in range(10):
            obs, _, _, _ = env.step(np.zeros((8, 1), dtype=np.float32))
        horizontal = np.abs(obs["velocity"][:, :2]).max(axis=1)
        assert np.all(horizontal > 1e-3) if expect_push else np.all(horizontal == 0.0)
        env.close()


def test_persistent_wrench_accelerates_the_root_body():
    wrench = Randomization.off().replace(wrench_interval=(0.05, 0.1), wrench_force=(2.0, 2.0, 0.0))
    env = make_drop(8, wrench, episode_steps=30, floor=-100.0)
    env.reset()
    speeds = []
    for _ in range(20):
        obs, _, _, _ = env.step(np.zeros((8, 1), dtype=np.float32))
        speeds.append(np.linalg.norm(obs["velocity"][:, :2], axis=1))
    assert np.all(speeds[-1] > 1e-3)
    env.close()


def test_termination_ends_the_episode_without_truncation():
    env = make_drop(4, Randomization.off(), episode_steps=50)
    env.reset()
    t, done = 0, np.zeros(4, dtype=bool)
    while not done.any():
        obs, _reward, done, infos = env.step(np.zeros((4, 1), dtype=np.float32))
        t += 1
    # semi-implicit Euler: z after n solver steps = -g dt^2 n (n + 1) / 2, below -0.05 m from n = 10
    assert done.all() and t == 5
    for info in infos:
        assert info["TimeLimit.truncated"] is False and info["episode"]["l"] == t
        assert info["terminal_observation"]["velocity"][2] < -0.9
    np.testing.assert_array_equal(obs["velocity"], 0.0)  # the new episodes start at rest
    env.close()


def test_odd_number_of_solver_steps_replays_like_eager_execution():
    """With 3 solver steps per env step the env copies the last substep back into its state buffer."""
    pushes = Randomization.off().replace(push_interval=(0.04, 0.08), push_linear=(0.5, 0.5, 0.5))
    envs = []
    for capture in (True, False):
        task = Drop(4, wp.get_device("cpu"), DropConfig(decimation=3, floor=-100.0), pushes, seed=3)
        envs.append(NewtonVecEnv(task, capture_graph=capture))
    assert envs[0]._graph is not None and envs[1]._graph is None
    trajectories = []
    for env in envs:
        env.reset()
        trajectories.append([env.step(np.zeros((4, 1), dtype=np.float32))[0]["velocity"] for _ in range(12)])
        env.close()
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
    assert np.abs(trajectories[0][-1]).max() > 0.1
