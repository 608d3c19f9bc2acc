"""Screwdriving-v0: thread physics, IK, the bent tool, the scripted controller and robustness (CPU)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import warp as wp
from gymnasium.utils.env_checker import check_env

from experiments import scripted_screwdriver as scripted
from newton_tasks import make_vec_env
from newton_tasks.robots import arm
from newton_tasks.screw_thread import ScrewSpec

TASK = "Screwdriving-v0"
PITCH = 1.25e-3
BIT_COORD = arm.ARM_DOF




def bit_angle(env) -> np.ndarray:
    """Bit joint angle of every world [rad]."""
    task = env.task
    return task.sim.state.joint_q.numpy().reshape(env.num_envs, task.coord_stride)[:, BIT_COORD]


def tip_pose(env) -> tuple[np.ndarray, np.ndarray]:
    """Physical bit tip position and tool axis of every world, from the simulated bodies."""
    body_q = env.task.sim.state.body_q.numpy()[env.task.bit_body.numpy()]
    tips, axes = [], []
    for x in body_q:
        pose = wp.transform(wp.vec3(*x[:3]), wp.quat(*x[3:]))
        tips.append(wp.transform_point(pose, wp.vec3(0.0, 0.0, arm.BIT_LENGTH)))
        axes.append(wp.transform_vector(pose, wp.vec3(0.0, 0.0, 1.0)))
    return np.array(tips), np.array(axes)


def remaining_travel(obs) -> np.ndarray:
    """Height of the bolt above seated, from the bolt->seated observation [m]."""
    return -obs["state"][:, 11]


def drive(env, controller, obs, steps, *, turn=None, obs_offset=None, record=None):
    """Step ``env`` with ``controller``; ``turn`` forces the bit command, ``obs_offset`` biases the socket it sees,
    ``record(obs)`` is called after every step. Returns the last observations, progress and rewards."""
    for _ in range(steps):
        seen = {k: v.copy() for k, v in obs.items()}
        if obs_offset is not None:
            seen["state"][:, 0:3] += obs_offset
        actions = controller(seen)
        if turn is not None:
            actions[:, 6] = -1.0 if turn else 1.0
        obs, reward, _, infos = env.step(actions)
        if record is not None:
            record(obs)
    return obs, np.array([info["progress"] for info in infos]), reward


@pytest.fixture(scope="module")
def screw_run():
    """One nominal world: engage the socket without turning, turn the bit one revolution, then seat and keep turning."""
    env = make_vec_env(TASK, num_envs=1, device="cpu", randomize=False, seed=0)
    controller = scripted.ScriptedScrewdriver()
    obs = env.reset()
    controller.reset(obs)
    obs, _, reward = drive(env, controller, obs, 150, turn=False)
    out = {"engagement_before": float(env.task.engagement.numpy()[0]), "travel_before": remaining_travel(obs)[0],
           "reward_engaged": reward[0] * env.task.config.episode_steps}
    start_angle, start_travel = bit_angle(env)[0], remaining_travel(obs)[0]
    turned = 0
    while bit_angle(env)[0] - start_angle < 2 * math.pi:
        obs, _, _ = drive(env, controller, obs, 1, turn=True)
        turned += 1
        assert turned < 100, "the bit did not complete a turn"
    obs, _, _ = drive(env, controller, obs, 2, turn=False)
    out["bit_turns"] = (bit_angle(env)[0] - start_angle) / (2 * math.pi)
    out["advance"] = start_travel - remaining_travel(obs)[0]
    obs, progress, reward = drive(env, controller, obs, 150)
    out["seated_progress"] = progress[0]
    out["reward_seated"] = reward[0] * env.task.config.episode_steps
    out["seated_travel"] = remaining_travel(obs)[0]
    angle, spin_start = env.task.bolt_angle.numpy()[0], bit_angle(env)[0]
    obs, progress, _ = drive(env, controller, obs, 50, turn=True)
    out["overdriven_progress"] = progress[0]
    out["overdriven_bolt_angle_change"] = env.task.bolt_angle.numpy()[0] - angle
    out["overdriven_bit_turns"] = (bit_angle(env)[0] - spin_start) / (2 * math.pi)
    out["overdriven_bolt_speed_obs"] = obs["state"][0, 18:21]
    yield out
    env.close()


def test_bit_rests_in_socket_without_turning_the_bolt(screw_run):
    assert screw_run["engagement_before"] > 0.99
    assert screw_run["travel_before"] == pytest.approx(3 * PITCH, abs=1e-7)


def test_one_bit_turn_advances_one_pitch(screw_run):
    advance_per_turn = screw_run["advance"] / screw_run["bit_turns"]
    assert screw_run["bit_turns"] >= 1.0
    assert advance_per_turn == pytest.approx(PITCH, rel=0.05)


def test_bolt_stops_when_seated(screw_run):
    assert screw_run["seated_progress"] == pytest.approx(1.0)
    assert screw_run["seated_travel"] == pytest.approx(0.0, abs=1e-7)
    # the bit keeps spinning (it slips in the socket) while the seated bolt does not move
    assert screw_run["overdriven_bit_turns"] > 1.0
    assert screw_run["overdriven_bolt_angle_change"] == 0.0
    assert screw_run["overdriven_progress"] == pytest.approx(1.0)
    np.testing.assert_allclose(screw_run["overdriven_bolt_speed_obs"], 0.0, atol=1e-6)


def test_reward_pays_for_seating(screw_run):
    """Per-step reward x episode length (normaliser 2744 per step): the depth term (2048) pays once seated."""
    assert screw_run["reward_seated"] > 0.9
    assert screw_run["reward_engaged"] < 0.25


def test_episode_progress_is_the_final_travel_fraction():
    """The episode scores where the bolt ended (1 = seated), not the mean over the steps it took to get there."""
    env = make_vec_env(TASK, num_envs=1, device="cpu", randomize=False, seed=0, episode_steps=300)
    controller = scripted.ScriptedScrewdriver()
    obs = env.reset()
    controller.reset(obs)
    progress = []
    for _ in range(300):
        obs, _, done, infos = env.step(controller(obs))
        progress.append(infos[0]["progress"])
    env.close()
    assert done[0] and progress[0] == 0.0 and progress[-1] == pytest.approx(1.0)
    assert infos[0]["episode"]["progress"] == progress[-1] > np.mean(progress) + 0.2


@pytest.fixture(scope="module")
def random_env():
    """Four worlds with the default domain randomisation."""
    env = make_vec_env(TASK, num_envs=4, device="cpu", seed=3)
    yield env
    env.close()


def test_lead_in_captures_a_near_miss_and_the_head_stops_a_wide_one(random_env):
    """The controller aims 0, 1, 2.5 and 4 mm beside the socket (mouth: 0.1 mm clearance + 2 mm lead-in)."""
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 1e-3, 0.0], [2.5e-3, 0.0, 0.0], [0.0, -4e-3, 0.0]], dtype=np.float32)
    controller = scripted.ScriptedScrewdriver(align_tolerance=2e-4, abort_tolerance=5e-3)
    obs = random_env.reset()
    controller.reset(obs)
    push = np.zeros(4)
    engagement = np.zeros(4)

    def record(obs):
        push[:] = np.maximum(push, obs["state"][:, 23])
        engagement[:] = np.maximum(engagement, random_env.task.engagement.numpy())

    obs, progress, _ = drive(random_env, controller, obs, 300, obs_offset=offsets, record=record)
    assert progress[0] >= 0.9 and progress[1] >= 0.9
    np.testing.assert_array_equal(progress[2:], 0.0)
    # the offset bits press on the head (tool contact force > 5 N up) but never grip
    assert np.all(push > 5.0)
    np.testing.assert_array_equal(engagement[2:], 0.0)


def test_tilt_beyond_clearance_does_not_turn(random_env):
    """The controller holds the tool 0, 6.5, 9 and 12 deg off the bolt axis (full grip to 5 deg, entry up to 8 deg)."""
    tilts = np.radians([0.0, 6.5, 9.0, 12.0])
    controller = scripted.ScriptedScrewdriver()
    tilt_about_x = scripted.rotvec_to_matrix(np.stack([tilts, 0 * tilts, 0 * tilts], axis=1))
    controller.target_rot = tilt_about_x @ controller.target_rot
    obs = random_env.reset()
    controller.reset(obs)
    obs, progress, _ = drive(random_env, controller, obs, 300)
    _, axes = tip_pose(random_env)
    np.testing.assert_allclose(np.degrees(np.arccos(-axes[:, 2])), np.degrees(tilts), atol=0.3)
    assert progress[0] >= 0.9 and progress[1] >= 0.9
    np.testing.assert_array_equal(progress[2:], 0.0)


def test_scripted_controller_seats_the_bolt_on_the_nominal_arm(random_env):
    progress = scripted.run(random_env, steps=300)
    assert np.all(progress >= 0.9), progress


def test_scripted_controller_fails_with_the_bent_tool_and_seats_the_bolt_when_told_the_bend():
    env = make_vec_env(TASK, num_envs=4, device="cpu", seed=3, degradation="tool_misalignment")
    unaware = scripted.run(env, steps=300)
    aware = scripted.run(env, steps=300, bend=env.task.degradations["tool_misalignment"])
    env.close()
    assert np.all(unaware < 0.05), unaware
    assert np.all(aware >= 0.9), aware


@pytest.fixture(scope="module")
def twin_env():
    """Two nominal worlds that start in the same configuration; world 1 gets the bent tool."""
    env = make_vec_env(TASK, num_envs=2, device="cpu", randomize=False, seed=0, reset_noise_deg=0.0)
    env.set_degradation("tool_misalignment", worlds=[1])
    yield env
    env.close()


def test_nominal_kinematics_match_the_simulated_arm(twin_env):
    obs = twin_env.reset()
    tips, _ = tip_pose(twin_env)
    np.testing.assert_allclose(obs["proprio"][0, 0:3], tips[0], atol=1e-6)


def test_tool_misalignment_displaces_the_true_tip_as_the_geometry_predicts(twin_env):
    obs = twin_env.reset()
    tips, axes = tip_pose(twin_env)
    bend = math.radians(15.0)
    # the tip swings on a circle of radius TOOL_LENGTH about the flange x-axis: chord 2 L sin(bend / 2)
    chord = 2.0 * arm.TOOL_LENGTH * math.sin(bend / 2.0)
    assert chord == pytest.approx(0.019579, abs=1e-6)
    assert np.linalg.norm(tips[1] - obs["proprio"][1, 0:3]) == pytest.approx(chord, abs=1e-5)
    # the displacement is exactly the flange-frame rotation of the tool vector
    tcp_rot = scripted.rot6d_to_matrix(obs["proprio"][1:2, 3:9].astype(np.float64))[0]
    flange_x = tcp_rot[:, 0]
    tool = arm.TOOL_LENGTH * tcp_rot[:, 2]
    rotated = tool * math.cos(bend) + np.cross(flange_x, tool) * math.sin(bend)
    np.testing.assert_allclose(tips[1] - obs["proprio"][1, 0:3], rotated - tool, atol=1e-5)
    assert math.degrees(math.acos(np.clip(np.dot(axes[0], axes[1]), -1, 1))) == pytest.approx(15.0, abs=1e-3)


def test_tool_misalignment_leaves_the_nominal_observations_unchanged(twin_env):
    obs = twin_env.reset()
    for _ in range(10):
        np.testing.assert_allclose(obs["proprio"][0], obs["proprio"][1], atol=1e-5)
        np.testing.assert_allclose(obs["state"][0, :21], obs["state"][1, :21], atol=1e-5)
        obs, _, _, _ = twin_env.step(np.tile([[0.1, 0.0, 0.05, 0.0, 0.0, 0.1, 1.0]], (2, 1)).astype(np.float32))


def test_unknown_degradation_names_the_available_one(twin_env):
    with pytest.raises(ValueError, match="tool_misalignment"):
        twin_env.set_degradation("bent_tool")


def test_removing_the_degradation_restores_the_straight_tool(twin_env):
    twin_env.set_degradation(None)
    obs = twin_env.reset()
    tips, _ = tip_pose(twin_env)
    np.testing.assert_allclose(tips, obs["proprio"][:, 0:3], atol=1e-6)
    twin_env.set_degradation("tool_misalignment", worlds=[1])


def test_ik_tracks_a_relative_pose_command_within_1mm(twin_env):
    obs = twin_env.reset()
    start = obs["proprio"][0].astype(np.float64)
    action = np.array([[0.3, -0.2, 0.25, 0.2, -0.3, 0.1, 1.0]] * 2, dtype=np.float32)
    twin_env.step(action)
    for _ in range(100):
        obs, _, _, _ = twin_env.step(np.zeros((2, 7), np.float32) + np.array([0, 0, 0, 0, 0, 0, 1]))
    goal_pos = start[0:3] + 0.1 * action[0, 0:3]
    start_rot = scripted.rot6d_to_matrix(start[None, 3:9])[0]
    goal_rot = scripted.rotvec_to_matrix(0.1 * action[:1, 3:6].astype(np.float64))[0] @ start_rot
    reached_rot = scripted.rot6d_to_matrix(obs["proprio"][:1, 3:9].astype(np.float64))[0]
    assert np.linalg.norm(obs["proprio"][0, 0:3] - goal_pos) < 1e-3
    assert np.linalg.norm(scripted.matrix_to_rotvec((reached_rot @ goal_rot.T)[None])[0]) < math.radians(0.5)


@pytest.mark.parametrize("change", [{"pitch": 0.0}, {"turns": -1.0}, {"lead_in": float("nan")}])
def test_screw_spec_rejects_bad_values(change):
    with pytest.raises(ValueError, match=next(iter(change))):
        ScrewSpec(**change)


def test_graph_replay_matches_eager_steps():
    """Every per-step launch (IK, bit, bolt substeps, rewards) is inside the captured graph."""
    runs = []
    for capture in (True, False):
        # the nut right under the initial TCP, so that the bolt turns within a few eager steps
        env = make_vec_env(TASK, num_envs=2, device="cpu", seed=5, capture_graph=capture, reset_noise_deg=0.0,
                           nut_position=(0.5545, 0.0, 0.535))
        controller = scripted.ScriptedScrewdriver()
        obs = env.reset()
        controller.reset(obs)
        obs, progress, reward = drive(env, controller, obs, 60)
        runs.append((obs, progress, reward))
        env.close()
    (obs_g, progress_g, reward_g), (obs_e, progress_e, reward_e) = runs
    assert progress_g.max() > 0.1
    for key in obs_g:
        np.testing.assert_allclose(obs_g[key], obs_e[key], atol=1e-4)
    np.testing.assert_allclose(progress_g, progress_e, atol=1e-4)
    np.testing.assert_allclose(reward_g, reward_e, atol=1e-7)


def test_vec_env_contract(check_vec_env_contract):
    env = make_vec_env(TASK, num_envs=3, device="cpu", seed=0, episode_steps=5)
    check_vec_env_contract(env)
    env.close()


def test_gymnasium_one_world_env_passes_check_env():
    env = gym.make(f"newton_tasks/{TASK}")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_no_nan_in_100k_randomised_world_steps():
    """128 randomised worlds x 800 steps (through an auto-reset): scripted moves plus heavy action noise."""
    env = make_vec_env(TASK, num_envs=128, device="cpu", seed=7)
    rng = np.random.default_rng(0)
    controller = scripted.ScriptedScrewdriver()
    obs = env.reset()
    controller.reset(obs)
    largest_reward = 0.0
    for step in range(800):
        if step == env.task.config.episode_steps:
            controller.reset(obs)
        actions = np.clip(controller(obs) + rng.normal(0.0, 0.5, (128, 7)), -1, 1).astype(np.float32)
        obs, reward, _, _infos = env.step(actions)
        assert np.isfinite(reward).all() and all(np.isfinite(v).all() for v in obs.values()), f"step {step}"
        largest_reward = max(largest_reward, float(np.abs(reward).max()))
    state = env.task.sim.state
    assert np.isfinite(state.joint_q.numpy()).all() and np.isfinite(state.body_q.numpy()).all()
    assert largest_reward <= 1.0 / env.task.config.episode_steps
    env.close()
