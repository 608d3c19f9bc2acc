"""PlanetaryTraversal-v0: rover physics, the obstacle course, wheel_failure, the scripted controller (CPU)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from experiments import scripted_rover
from newton_tasks import make_vec_env
from newton_tasks.robots import rover
from newton_tasks.tasks.planetary_traversal import SEIZED_STEER_ANGLE, PlanetaryTraversalConfig
from newton_tasks.terrain import FEATURES, TerrainConfig, generate_course

TASK = "PlanetaryTraversal-v0"
WHEEL_SPEED_PER_ACTION = 1.5708
"""rad/s of wheel speed per unit wheel action (TASKS.md)."""
SEIZED = [rover.FRONT_RIGHT_WHEEL, rover.FRONT_RIGHT_STEER]
FREE = [j for j in range(rover.NUM_JOINTS) if j not in SEIZED]


def root_pose(env) -> tuple[np.ndarray, np.ndarray]:
    """Chassis position (W, 3) and yaw (W,) of every world."""
    body_q = env.task.sim.state.body_q.numpy()[env.task.root_bodies.numpy()]
    x, y, z, w = body_q[:, 3:].T
    return body_q[:, :3], np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def joint_positions(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Joint positions from the ``proprio="joints"`` observation."""
    return obs["proprio"][:, 6:6 + rover.NUM_JOINTS]


def line_frame(env, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance along and left of each world's line, from its start."""
    d = env.task.heading.numpy()[:, :2]
    r = position[:, :2] - env.task.start.numpy()[:, :2]
    return (r * d).sum(1), d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]


# ---------------------------------------------------------------- flat ground: speed, steering, failure drift
DRIVE = 0.8
FLAT_STEPS = 150  # 6 s


@pytest.fixture(scope="module")
def flat_drive():
    """Five nominal worlds on flat ground: straight, steer left, steer right, straight with wheel_failure,
    and parked (zero action)."""
    env = make_vec_env(TASK, num_envs=5, device="cpu", randomize=False, seed=0, terrain="flat", proprio="joints",
                       seized_steer_angle=SEIZED_STEER_ANGLE)
    obs = env.reset()
    env.set_degradation("wheel_failure", worlds=[3])
    steer = np.array([0.0, 0.3, -0.3, 0.0, 0.0])
    p0, yaw0 = root_pose(env)
    for _ in range(FLAT_STEPS):
        q = joint_positions(obs)
        actions = np.zeros((5, 12), np.float32)
        actions[:4, 0:4] = DRIVE
        # four-wheel steering toward +-0.3 rad: fronts into the turn, rears against it
        actions[:4, 4:8] = (steer[:4, None] * np.array([1.0, 1.0, -1.0, -1.0]) - q[:4, 4:8]) / 0.7854
        obs, _, _, infos = env.step(actions)
    p1, yaw1 = root_pose(env)
    yield {"env": env, "p0": p0, "p1": p1, "yaw_change": np.angle(np.exp(1j * (yaw1 - yaw0))),
           "progress": np.array([info["progress"] for info in infos]), "steer_q": joint_positions(obs)[:, 4:8]}
    env.close()


def test_drives_straight_at_commanded_speed(flat_drive):
    env, p1 = flat_drive["env"], flat_drive["p1"]
    along, lateral = line_frame(env, p1)
    speed = along[0] / (FLAT_STEPS * env.control_dt)
    expected = DRIVE * WHEEL_SPEED_PER_ACTION * rover.RoverGeometry().wheel_radius
    assert abs(speed - expected) < 0.1 * expected, (speed, expected)
    assert abs(lateral[0]) < 0.02 and abs(flat_drive["yaw_change"][0]) < 0.02


def test_target_speed_is_at_most_60_percent_of_top_speed():
    top = rover.WHEEL_DRIVE.max_speed * rover.RoverGeometry().wheel_radius  # the drive's speed cap
    assert PlanetaryTraversalConfig().target_speed <= 0.6 * top


def test_progress_is_one_on_the_line_at_speed_and_zero_parked(flat_drive):
    """World 0 drives the line above the target speed, world 4 stays parked."""
    progress = flat_drive["progress"]
    assert progress[0] > 0.95 and progress[4] < 0.02, progress


def test_steering_turns_the_expected_way(flat_drive):
    yaw = flat_drive["yaw_change"]
    assert yaw[1] > 0.2, "positive steer (fronts to the left) must turn left"
    assert yaw[2] < -0.2, "negative steer must turn right"
    assert abs(yaw[1] + yaw[2]) < 0.1 * abs(yaw[1]), "left and right turns must be symmetric"


def test_wheel_failure_changes_straight_line_drift(flat_drive):
    env, p1 = flat_drive["env"], flat_drive["p1"]
    along, lateral = line_frame(env, p1)
    yaw = flat_drive["yaw_change"]
    assert yaw[3] < -0.1 and lateral[3] < lateral[0] - 0.03, "a seized front-right wheel drags the rover right"
    assert along[3] < 0.9 * along[0], "a seized wheel slows the rover"
    assert abs(yaw[3] - yaw[0]) > 5 * max(abs(yaw[0]), 0.01)
    assert flat_drive["steer_q"][3, 1] == pytest.approx(SEIZED_STEER_ANGLE, abs=1e-3)


def test_without_a_fixed_angle_the_steer_seizes_where_the_failure_finds_it():
    env = make_vec_env(TASK, num_envs=2, device="cpu", randomize=False, seed=0, terrain="flat", proprio="joints",
                       seized_steer_angle=None)
    env.reset()
    actions = np.zeros((2, 12), np.float32)
    actions[:, rover.FRONT_RIGHT_STEER] = 0.5  # turn the steer for a while
    for _ in range(25):
        obs, *_ = env.step(actions)
    at_failure = joint_positions(obs)[:, rover.FRONT_RIGHT_STEER].copy()
    assert np.all(np.abs(at_failure) > 0.3)
    env.set_degradation("wheel_failure", worlds=[1])
    actions[:, rover.FRONT_RIGHT_STEER] = -1.0  # then command it back hard
    for _ in range(25):
        obs, *_ = env.step(actions)
    steer = joint_positions(obs)[:, rover.FRONT_RIGHT_STEER]
    assert steer[1] == pytest.approx(at_failure[1], abs=2e-3)
    assert steer[0] < at_failure[0] - 0.3, "the healthy world's steer follows its action"
    env.close()


def test_wheel_failure_switches_off_at_run_time(flat_drive):
    env = flat_drive["env"]
    env.set_degradation(None)
    actions = np.zeros((env.num_envs, 12), np.float32)
    actions[:, rover.FRONT_RIGHT_STEER] = 1.0
    actions[:, rover.FRONT_RIGHT_WHEEL] = 1.0
    before = joint_positions(env.step(actions)[0])
    for _ in range(10):
        obs, _, _, _ = env.step(actions)
    moved = joint_positions(obs) - before
    assert (moved[:, rover.FRONT_RIGHT_STEER] > 0.1).all() and (moved[:, rover.FRONT_RIGHT_WHEEL] > 0.3).all()


def test_render_shows_rover_and_terrain(flat_drive):
    env = flat_drive["env"]
    env.render_mode = "rgb_array"
    image = env.render()
    assert image.shape == (192, 256, 3) and image.dtype == np.uint8
    assert image.reshape(-1, 3).std(axis=0).mean() > 10.0, "a blank image"


# ---------------------------------------------------------------- slope
def test_rests_on_a_slope_without_sliding():
    env = make_vec_env(TASK, num_envs=4, device="cpu", randomize=False, seed=3, terrain="incline", incline_grade=0.3)
    env.reset()
    zero = np.zeros((4, 12), np.float32)
    for _ in range(50):  # settle for 2 s
        env.step(zero)
    p0, _ = root_pose(env)
    for _ in range(250):  # then 10 s
        env.step(zero)
    p1, _ = root_pose(env)
    env.close()
    assert np.isfinite(p1).all()
    assert np.linalg.norm(p1 - p0, axis=1).max() < 0.02, p1 - p0


# ---------------------------------------------------------------- 100 K randomised world-steps of random actions
ROLLOUT_WORLDS = 64
ROLLOUT_STEPS = 1600
LOCK_STEPS = 750  # 30 s of random actions on seized joints


@pytest.fixture(scope="module")
def random_rollout():
    """64 randomised worlds on the course, random actions, 16 s episodes (resets and re-randomisation
    included); wheel_failure in half the worlds from 1 s on."""
    env = make_vec_env(TASK, num_envs=ROLLOUT_WORLDS, device="cpu", seed=7, episode_steps=400, proprio="joints")
    course = env.task.course
    rng = np.random.default_rng(0)
    failed = np.arange(ROLLOUT_WORLDS) % 2 == 1
    obs = env.reset()
    stats = {"finite": True, "min_clearance": np.inf, "max_extent": 0.0, "episodes": 0}
    lock_q = None
    q_min = np.full((ROLLOUT_WORLDS, rover.NUM_JOINTS), np.inf)
    q_max = -q_min
    lock_error = np.zeros((ROLLOUT_WORLDS, len(SEIZED)))
    for step in range(ROLLOUT_STEPS):
        if step == 25:
            env.set_degradation("wheel_failure", worlds=np.flatnonzero(failed))
            lock_q = joint_positions(obs)[:, SEIZED].copy()  # wheel and steer seize where they are
        obs, _, dones, _ = env.step(rng.uniform(-1, 1, (ROLLOUT_WORLDS, 12)).astype(np.float32))
        stats["episodes"] += int(dones.sum())
        q = joint_positions(obs)
        if lock_q is not None and step < 25 + LOCK_STEPS:
            lock_error = np.maximum(lock_error, np.abs(q[:, SEIZED] - lock_q))
            q_min, q_max = np.minimum(q_min, q), np.maximum(q_max, q)
        if step % 10 == 0:
            p, _ = root_pose(env)
            stats["finite"] &= bool(np.isfinite(p).all() and all(np.isfinite(v).all() for v in obs.values()))
            clearance = p[:, 2] - course.height_at(p[:, 0], p[:, 1])
            stats["min_clearance"] = min(stats["min_clearance"], float(clearance.min()))
            stats["max_extent"] = max(stats["max_extent"], float(np.abs(p[:, :2]).max()))
    stats.update(failed=failed, lock_error=lock_error, q_range=q_max - q_min)
    yield stats
    env.close()


def test_no_nan_and_no_falling_through_terrain(random_rollout):
    assert ROLLOUT_WORLDS * ROLLOUT_STEPS >= 100_000
    assert random_rollout["finite"]
    assert random_rollout["episodes"] == ROLLOUT_WORLDS * (ROLLOUT_STEPS // 400), "worlds must auto-reset"
    # the chassis centre rides ~0.2 m above ground; through the terrain it would be far below it
    assert random_rollout["min_clearance"] > 0.0, random_rollout["min_clearance"]
    assert random_rollout["max_extent"] < TerrainConfig().size / 2 - 1.0


def test_seized_joints_hold_within_1_mrad_while_others_respond(random_rollout):
    failed, lock_error, q_range = random_rollout["failed"], random_rollout["lock_error"], random_rollout["q_range"]
    assert lock_error[failed].max() < 1e-3, lock_error[failed].max()
    assert (lock_error[~failed] > 0.05).all(), "nominal front-right joints must move under random actions"
    assert (q_range[failed][:, FREE] > 0.01).all(), "the other joints of a failed rover must still respond"


# ---------------------------------------------------------------- the scripted controller
SCRIPTED_STEPS = 750  # 30 s


def test_scripted_controller_solves_and_failure_hurts():
    env = make_vec_env(TASK, num_envs=16, device="cpu", seed=11, proprio="joints")
    failed = np.arange(16) >= 8
    env.set_degradation("wheel_failure", worlds=np.flatnonzero(failed))
    _, per_world = scripted_rover.run_episode(env, scripted_rover.ScriptedRover(), SCRIPTED_STEPS)
    env.close()
    nominal, degraded = per_world[~failed].mean(), per_world[failed].mean()
    assert nominal >= 0.8, nominal
    assert degraded < nominal - 0.1, (nominal, degraded)


def test_lifting_the_seized_wheel_recovers_the_drive():
    """The failure-aware reference: the front roll lifts the seized wheel and the other three drive."""
    scores = {}
    for lift in (False, True):
        env = make_vec_env(TASK, num_envs=8, device="cpu", seed=11, proprio="joints", degradation="wheel_failure")
        controller = scripted_rover.ScriptedRover(drive=1.0, lift_seized_wheel=lift)
        scores[lift], _ = scripted_rover.run_episode(env, controller, SCRIPTED_STEPS)
        env.close()
    assert scores[True] > max(0.6, scores[False] + 0.2), scores


# ---------------------------------------------------------------- env contract
def test_vec_env_contract(check_vec_env_contract):
    env = make_vec_env(TASK, num_envs=3, device="cpu", seed=0, episode_steps=5)
    assert env.observation_space["proprio"].shape == (6,), "SRB's rover proprio is the IMU only"
    check_vec_env_contract(env)
    with pytest.raises(ValueError, match="wheel_failure"):
        env.set_degradation("wheel_falure")
    env.close()


def test_gymnasium_one_world_env_passes_check_env():
    env = gym.make(f"newton_tasks/{TASK}")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


# ---------------------------------------------------------------- the course
def test_course_is_seeded_and_has_every_feature():
    a, b, c = generate_course(seed=1), generate_course(seed=1), generate_course(seed=2)
    assert np.array_equal(a.heights, b.heights) and not np.array_equal(a.heights, c.heights)
    assert set(np.unique(a.kinds[a.kinds >= 0])) == set(range(len(FEATURES)))
    assert ((a.kinds >= 0) == (np.add.outer(np.arange(len(a.kinds)), np.arange(len(a.kinds))) % 2 == 1)).all()
    assert 0.45 < (a.heights != 0).mean(), "background roughness and features must cover the course"
    cfg = a.config
    assert a.heights.shape == (round(cfg.size / cfg.resolution) + 1,) * 2
    assert len(a.spawn_xyz) >= 16
    # 120 s at the top wheel speed from the farthest spawn pad stays on the course
    reach = 120.0 * WHEEL_SPEED_PER_ACTION * rover.RoverGeometry().wheel_radius
    assert np.abs(a.spawn_xyz[:, :2]).max() + reach < cfg.size / 2


def test_bad_terrain_options_raise():
    with pytest.raises(ValueError, match="terrain"):
        make_vec_env(TASK, num_envs=1, device="cpu", terrain="moon")
    with pytest.raises(ValueError, match="features"):
        TerrainConfig(features=("lava",))
    with pytest.raises(ValueError, match="proprio"):
        make_vec_env(TASK, num_envs=1, device="cpu", proprio="lidar")
