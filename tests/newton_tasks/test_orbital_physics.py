"""Physics of OrbitalNavigation-v0: thruster table, momentum conservation, thruster failure, target walk."""

from __future__ import annotations

import re

import numpy as np
import pytest

from experiments import scripted_spacecraft as spacecraft
from experiments import task_baselines
from newton_tasks import make_vec_env

# TASKS.md section 2, written out independently of newton_tasks.robots.spacecraft
CORNERS = {0: (0.15, 0.15, 0.15), 3: (0.15, -0.15, -0.15), 6: (-0.15, 0.15, -0.15), 9: (-0.15, -0.15, 0.15)}
EXHAUSTS = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0), (0, -1, 0), (0, 0, -1),
            (-1, 0, 0), (0, 1, 0), (0, 0, -1), (-1, 0, 0), (0, -1, 0), (0, 0, 1)]
MASS = 1500.0 * 0.3**3
INERTIA = MASS * (0.3**2 + 0.3**2) / 12.0
V_BODY = slice(18, 21)  # state obs: 12 last actions, 6 rot6d, then body-frame linear and angular velocity
W_BODY = slice(21, 24)


def table_force_torque(i: int) -> tuple[np.ndarray, np.ndarray]:
    position = np.array(CORNERS[3 * (i // 3)])
    force = -10.0 * np.array(EXHAUSTS[i], dtype=float)
    return force, np.cross(position, force)


def fire_each_thruster_once(env) -> dict[str, np.ndarray]:
    """World i fires thruster i at full command for one 0.1 s step, every other command negative."""
    env.seed(0)
    env.reset()
    actions = np.full((12, 12), -1.0, dtype=np.float32)
    np.fill_diagonal(actions, 1.0)
    obs, _, _, _ = env.step(actions)
    return obs


def test_each_thruster_gives_the_table_force_and_torque(orbital_thrusters):
    obs = fire_each_thruster_once(orbital_thrusters)
    for i in range(12):
        force, torque = table_force_torque(i)
        v, w = obs["state"][i, V_BODY], obs["state"][i, W_BODY]
        assert np.dot(v, force) / (np.linalg.norm(v) * 10.0) > 0.999, f"thruster {i} pushes along {v}"
        np.testing.assert_allclose(np.linalg.norm(v), 10.0 / MASS * 0.1, rtol=1e-3)
        np.testing.assert_allclose(w, torque / INERTIA * 0.1, atol=1e-4)
        assert np.all(np.sign(w[np.abs(torque) > 1e-6]) == np.sign(torque[np.abs(torque) > 1e-6]))


def test_thruster_failure_silences_thrusters_0_to_2_only(orbital_thrusters):
    nominal = fire_each_thruster_once(orbital_thrusters)["state"]
    orbital_thrusters.set_degradation("thruster_failure")
    try:
        assert orbital_thrusters.degradation.name == "thruster_failure"
        failed = fire_each_thruster_once(orbital_thrusters)["state"]
    finally:
        orbital_thrusters.set_degradation(None)
    np.testing.assert_array_equal(failed[:3, V_BODY], 0.0)
    np.testing.assert_array_equal(failed[:3, W_BODY], 0.0)
    np.testing.assert_array_equal(failed[3:], nominal[3:])
    assert orbital_thrusters.degradation is None
    np.testing.assert_array_equal(fire_each_thruster_once(orbital_thrusters)["state"], nominal)


def test_degradation_can_target_chosen_worlds(orbital_thrusters):
    orbital_thrusters.set_degradation("thruster_failure", worlds=[4])
    try:
        health = orbital_thrusters.task.health.numpy().copy()
    finally:
        orbital_thrusters.set_degradation(None)
    expected = np.ones((12, 12))
    expected[4, :3] = 0.0
    np.testing.assert_array_equal(health, expected)
    np.testing.assert_array_equal(orbital_thrusters.task.health.numpy(), 1.0)


def test_state_observation_holds_the_previous_action_as_srb(orbital_thrusters):
    env = orbital_thrusters
    env.seed(0)
    env.reset()
    rng = np.random.default_rng(0)
    first, second = (rng.uniform(-1, 1, (12, 12)).astype(np.float32) for _ in range(2))
    obs, _, _, _ = env.step(first)
    np.testing.assert_array_equal(obs["state"][:, :12], 0.0)  # a_{-1} = 0 at the start of an episode
    obs, _, _, _ = env.step(second)
    np.testing.assert_array_equal(obs["state"][:, :12], first)


def test_observed_action_current_shows_the_action_just_applied():
    env = make_vec_env("OrbitalNavigation-v0", num_envs=2, device="cpu", randomize=False, seed=0,
                       observed_action="current")
    env.reset()
    action = np.linspace(-1, 1, 24, dtype=np.float32).reshape(2, 12)
    obs, _, _, _ = env.step(action)
    np.testing.assert_array_equal(obs["state"][:, :12], action)
    env.close()
    with pytest.raises(ValueError, match="observed_action"):
        make_vec_env("OrbitalNavigation-v0", num_envs=1, device="cpu", observed_action="next")


def test_disturbance_wrench_acts_in_the_body_frame(orbital_thrusters):
    """A +x disturbance force pushes along the body's own x axis, whatever the attitude."""
    env = orbital_thrusters
    env.seed(0)
    env.reset()
    wrench = np.zeros((12, 6), dtype=np.float32)
    wrench[:, 0] = 1.0
    env.task.randomizer.wrench.assign(wrench)
    obs, _, _, _ = env.step(np.full((12, 12), -1.0, dtype=np.float32))
    env.reset()  # clears the wrench
    expected = np.zeros((12, 3))
    expected[:, 0] = 1.0 / MASS * 0.1
    np.testing.assert_allclose(obs["state"][:, V_BODY], expected, atol=1e-5)


def world_momenta(env) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular momentum of each spacecraft in the world frame."""
    roots = env.task.root_bodies.numpy()
    qd = env.task.sim.state.body_qd.numpy()[roots]
    q = env.task.sim.state.body_q.numpy()[roots, 3:]
    mass = env.model.body_mass.numpy()[roots]
    inertia = env.model.body_inertia.numpy()[roots]
    x, y, z, w = q.T
    R = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)
    world_inertia = R @ inertia @ R.transpose(0, 2, 1)
    return mass[:, None] * qd[:, :3], np.einsum("nij,nj->ni", world_inertia, qd[:, 3:])


def test_momentum_is_conserved_without_thrust_or_disturbance():
    env = make_vec_env("OrbitalNavigation-v0", num_envs=4, device="cpu", seed=2, episode_steps=1000,
                       randomize={"wrench_interval": None})  # masses, inertias and CoM randomised
    env.reset()
    p0, l0 = world_momenta(env)
    assert np.linalg.norm(p0, axis=1).min() > 0 and np.linalg.norm(l0, axis=1).min() > 0
    no_thrust = np.full((4, 12), -1.0, dtype=np.float32)
    for _ in range(300):  # 30 s
        env.step(no_thrust)
    p1, l1 = world_momenta(env)
    np.testing.assert_allclose(p1, p0, rtol=1e-5, atol=1e-7)
    # float32 rotation round trips in the integrator drift ~3e-4 over 1200 solver steps
    np.testing.assert_allclose(l1, l0, rtol=1e-3, atol=1e-6)
    env.close()


@pytest.fixture(scope="module")
def fast_target_env():
    """Nominal worlds whose target takes 0.4-0.6 m steps, so it reaches the +-4 m walls quickly."""
    env = make_vec_env("OrbitalNavigation-v0", num_envs=16, device="cpu", randomize=False, seed=3,
                       episode_steps=5000, target_step=(0.4, 0.6))
    yield env
    env.close()


def test_target_random_walk_stays_within_4m(fast_target_env):
    env = fast_target_env
    env.reset()
    idle = np.zeros((16, 12), dtype=np.float32)
    positions = []
    for _ in range(600):
        env.step(idle)
        positions.append(env.task.target_position.numpy().copy())
    positions = np.array(positions)
    assert np.abs(positions).max() <= 4.0 + 1e-5
    assert np.abs(positions).max() > 3.8, "the walk never came near a wall, reflection untested"
    moves = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    assert np.all(moves[0::2] > 0.0) and np.all(moves[1::2] == 0.0), "the target must move every 0.2 s"


def test_target_orientation_turns_toward_its_heading(orbital_random):
    env = orbital_random  # default walk: 2-8 cm steps, mostly far from the walls
    env.reset()
    idle = np.zeros((16, 12), dtype=np.float32)
    for _ in range(100):
        env.step(idle)
    x, y, z, w = env.task.target_rotation.numpy().T
    heading_x = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], -1)
    direction = env.task.target_direction.numpy()
    assert np.einsum("ni,ni->n", heading_x, direction).min() > 0.95


# Thruster pairs giving a pure body-frame force along +-x, +-y, +-z (their torques cancel).
PAIRS = {(0, 1): (6, 9), (0, -1): (0, 3), (1, 1): (4, 10), (1, -1): (1, 7), (2, 1): (5, 8), (2, -1): (2, 11)}
TARGET_BODY = slice(24, 27)


def translation_controller(obs: dict[str, np.ndarray]) -> np.ndarray:
    """PD on the body-frame target position and velocity, through the torque-free thruster pairs."""
    state = obs["state"]
    command = 2.0 * state[:, TARGET_BODY] - 4.0 * state[:, V_BODY]
    actions = np.full((state.shape[0], 12), -1.0, dtype=np.float32)
    for (axis, sign), pair in PAIRS.items():
        push = np.clip(sign * command[:, axis], 0.0, 1.0)
        actions[:, pair] = np.where(push > 0.0, push, -1.0)[:, None]
    return actions


def run_controller(degradation, policy) -> tuple[float, float]:
    """Mean progress over the last 10 s of an episode, and the final mean angular speed, on the
    position-only task with the slow walk (the controller above steers no attitude)."""
    env = make_vec_env("OrbitalNavigation-v0", num_envs=16, device="cpu", seed=0, degradation=degradation,
                       track_attitude=False, target_step=(0.005, 0.02))
    obs, progress = env.reset(), []
    for _ in range(299):
        obs, _, _, infos = env.step(policy(obs))
        progress.append([info["progress"] for info in infos])
    env.close()
    return float(np.mean(progress[-100:])), float(np.linalg.norm(obs["state"][:, W_BODY], axis=1).mean())


def test_observations_let_a_scripted_controller_track_the_target_until_thrusters_fail():
    idle_progress, _ = run_controller(None, lambda obs: np.full((16, 12), -1.0, dtype=np.float32))
    tracked, spin = run_controller(None, translation_controller)
    _, failed_spin = run_controller("thruster_failure", translation_controller)
    assert idle_progress < 0.2 and tracked > 0.9
    assert failed_spin > 3.0 * spin, "without thrusters 0-2 the pairs no longer cancel their torques"


def test_task_baselines_prints_one_line_per_task(monkeypatch, capsys, tmp_path):
    """``experiments/task_baselines.py`` on orbital navigation (4 worlds): its last line, its table, its order."""
    monkeypatch.setattr("sys.argv", ["task_baselines.py", "--tasks", "OrbitalNavigation-v0", "--worlds", "4",
                                     "--out", str(tmp_path / "table.md")])
    task_baselines.main()
    last = capsys.readouterr().out.strip().splitlines()[-1]
    match = re.fullmatch(r"OrbitalNavigation-v0 zero (\S+) random (\S+) scripted (\S+) degraded (\S+) aware (\S+)",
                         last)
    assert match, last
    zero, random, scripted, degraded, aware = map(float, match.groups())
    assert scripted > 0.9 and scripted > max(zero, random) + 0.5 and degraded < scripted - 0.2
    assert aware > degraded + 0.2, "told the failure, the spacecraft re-allocates thrust to the working nine"
    assert "| `OrbitalNavigation-v0` |" in (tmp_path / "table.md").read_text()


def _angle_between(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation angle from xyzw quaternions ``q`` to ``r`` (rows)."""
    return 2.0 * np.arccos(np.clip(np.abs(np.sum(q * r, axis=1)), 0.0, 1.0))


def test_tracking_the_attitude_scales_progress_by_the_attitude_precision():
    """Same worlds, same zero action: with ``track_attitude`` each world's progress is the position
    progress times exp(-theta^2 / (2 * 0.5^2)) for its angle to the target's orientation."""
    progress, angles = {}, None
    for track in (False, True):
        env = make_vec_env("OrbitalNavigation-v0", num_envs=8, device="cpu", seed=3, randomize=False,
                           track_attitude=track)
        env.reset()
        _, _, _, infos = env.step(np.zeros((8, 12), np.float32))
        progress[track] = np.array([info["progress"] for info in infos])
        task = env.task
        craft = task.sim.state.body_q.numpy()[task.root_bodies.numpy(), 3:]
        angles = _angle_between(craft, task.target_rotation.numpy())
        env.close()
    np.testing.assert_allclose(progress[True], progress[False] * np.exp(-angles**2 / (2 * 0.5**2)), atol=1e-4)
    assert (progress[True] < progress[False] - 0.05).mean() > 0.5  # random start attitudes cost progress


def test_thrust_allocation_reproduces_a_reachable_wrench_without_the_failed_thrusters():
    """``scripted_spacecraft.allocate``: a wrench made by the nine working thrusters is found again,
    with the failed three at zero and every command in [0, 1]."""
    working = np.ones(12)
    working[[0, 1, 2]] = 0.0
    commands = np.random.default_rng(0).uniform(0.0, 1.0, (64, 12)) * working
    wrench = commands @ spacecraft.THRUSTER_WRENCHES.T
    found = spacecraft.allocate(wrench, working)
    assert np.all(found[:, :3] == 0.0) and found.min() >= 0.0 and found.max() <= 1.0
    np.testing.assert_allclose(found @ spacecraft.THRUSTER_WRENCHES.T, wrench, atol=0.02)


def test_a_spacecraft_told_of_bad_thrusters_refuses_unknown_ones():
    with pytest.raises(ValueError, match=r"failed thrusters must be in 0-11, got \(12,\)"):
        spacecraft.ScriptedSpacecraft(failed=(12,))
