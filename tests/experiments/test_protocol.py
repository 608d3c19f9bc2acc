"""The examples' ``cpu`` protocol on the Newton tasks: per-task model settings, the env options
every example runs with, and the scripted demonstrators that start traversal and screwdriving."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experiments.protocol import CPU
from experiments.scripted_screwdriver import ScriptedScrewdriver, rotvec_to_matrix
from experiments.task_baselines import demonstrator, noisy_policy, zero_policy
from experiments.tasks import OBSERVATION_SCALES, TASK_OPTIONS, ScaledObservation, in_task_units, make_env


def test_model_for_puts_the_task_config_over_the_protocols():
    screwdriving = CPU.model_for("Screwdriving-v0")
    assert screwdriving["config"]["actor_min_std"] == 0.001 and screwdriving["config"]["actor_max_std"] == 0.05
    assert screwdriving["config"]["scale_bc"] == 1.0
    assert "scale_bc" not in CPU.model_for("PlanetaryTraversal-v0")["config"]
    assert screwdriving["config"]["imag_last"] == CPU.model["config"]["imag_last"]
    assert CPU.model_for("OrbitalNavigation-v0") == CPU.model  # the shipped agent's settings
    assert CPU.model["config"]["actor_max_std"] == 0.4  # model_for copies; the protocol is untouched


def test_every_demonstrated_task_has_a_scripted_demonstrator():
    for task in CPU.demonstrations:
        assert callable(demonstrator(task)) and task in CPU.tasks


def screwdriver_obs(n: int, offset: float) -> dict[str, np.ndarray]:
    """Observations with the TCP at ``offset`` and the socket mouth 1 cm below it, pointing down."""
    proprio = np.zeros((n, 9), np.float32)
    proprio[:, 0:3] = offset
    proprio[:, 3:9] = [1.0, 0.0, 0.0, 0.0, -1.0, 0.0]
    state = np.zeros((n, 3), np.float32)
    state[:, 2] = -0.01
    return {"proprio": proprio, "state": state}


def test_screwdriver_resets_only_the_worlds_that_start_an_episode():
    screwdriver = ScriptedScrewdriver()
    screwdriver.reset(screwdriver_obs(3, 0.0))
    screwdriver(screwdriver_obs(3, 0.0))
    moved = screwdriver.cmd_pos.copy()
    screwdriver.reset(screwdriver_obs(3, 0.5), np.array([False, True, False]))
    np.testing.assert_allclose(screwdriver.cmd_pos[[0, 2]], moved[[0, 2]])
    np.testing.assert_allclose(screwdriver.cmd_pos[1], 0.5)
    assert not screwdriver.descending[1]


def test_screwdriving_demonstrator_restarts_the_controller_with_each_episode():
    act = demonstrator("Screwdriving-v0")
    first = act(screwdriver_obs(2, 0.0), np.array([True, True]))
    again = act(screwdriver_obs(2, 0.3), np.array([True, False]))  # world 0 restarts from the new TCP
    restarted = demonstrator("Screwdriving-v0")(screwdriver_obs(2, 0.3), np.array([True, True]))
    np.testing.assert_allclose(again[0], restarted[0])
    assert not np.allclose(again[1], restarted[1]) and first.shape == (2, 7)


def test_noisy_policy_adds_noise_of_the_given_std_inside_the_action_box():
    policy = noisy_policy(zero_policy(4), std=0.1, seed=0)
    actions = policy.act({"state": np.zeros((5000, 3), np.float32)})
    assert abs(actions.std() - 0.1) < 0.005 and np.abs(actions).max() <= 1.0


def test_make_env_runs_traversal_with_the_examples_options():
    env = make_env("PlanetaryTraversal-v0", broken=False, num_envs=1, seed=0, device="cpu")
    config = env.task.config
    assert (config.decimation, config.episode_steps, config.proprio) == (8, 750, "joints")
    assert env.observation_space["proprio"].shape == (30,)
    assert TASK_OPTIONS["PlanetaryTraversal-v0"] == {"decimation": 8, "episode_steps": 750, "proprio": "joints"}
    env.close()


def test_pretrain_starts_with_the_scripted_demonstrations_then_lets_the_actor_act(tmp_path):
    """The first ``demonstrations`` steps in the replay are the scripted screwdriver's (its bit
    command is always exactly +-1), the rest the actor's; the run's settings record both. A run
    resumed without its replay refills it before its next update: the controller's steps again,
    then its own actor's."""
    from experiments.pretraining import pretrain
    from sb3_dreamer.checkpoint import RunFolder

    protocol = dataclasses.replace(
        CPU, model=dict(size="debug", batch_size=4, batch_length=16, train_ratio=16.0, compile=False,
                        buffer_size=2_000), demonstrations={"Screwdriving-v0": 200})
    run = RunFolder(tmp_path / "run")
    model = pretrain(protocol, "Screwdriving-v0", steps=300, num_envs=2, seed=0, run=run, checkpoint_every=300)
    assert model.num_timesteps == 300 and model._n_updates > 0
    bit = model.replay_buffer.data["action"][:, :150, 6].abs().cpu().numpy()
    assert (bit[:, :100] == 1.0).all() and not (bit[:, 100:] == 1.0).all()
    shown = model.replay_buffer.data["demonstrated"][:, :150].cpu().numpy()
    assert shown[:, :100].all() and not shown[:, 100:].any()
    assert run.latest().metadata == {"task": "Screwdriving-v0", "envs": 2, "seed": 0, "broken": False,
                                     "options": TASK_OPTIONS["Screwdriving-v0"], "demonstrations": 200,
                                     "model": protocol.model_for("Screwdriving-v0"), "reward_scale": 15_000.0,
                                     "observation_scales": {"state": [[0, 3, 100.0], [9, 12, 1000.0]]}}
    resumed = pretrain(protocol, "Screwdriving-v0", steps=600, num_envs=2, seed=0, run=run, resume_run=True,
                       refill_steps=100)
    assert resumed.num_timesteps == 600 and resumed._n_updates == model._n_updates  # refilled, not trained
    shown = resumed.replay_buffer.data["demonstrated"][:, :150].cpu().numpy()
    assert shown[:, :100].all() and not shown[:, 100:].any() and len(resumed.replay_buffer) >= 300
    for other in (dataclasses.replace(protocol, demonstrations={}), dataclasses.replace(protocol, task_config={})):
        with pytest.raises(ValueError, match="started with"):  # a run of other settings is not resumed
            pretrain(other, "Screwdriving-v0", steps=700, num_envs=2, seed=0, run=run, resume_run=True)


def test_demonstrator_of_a_task_without_a_scripted_controller_is_refused():
    with pytest.raises(ValueError, match="no scripted controller for 'PointReach'"):
        demonstrator("PointReach")


def test_screwdriver_steps_stay_within_one_unit_action():
    """With a small ``action_scale`` the step limits shrink to one unit action, so the clipped
    action sent is the step the controller integrates into its copy of the command."""
    screwdriver = ScriptedScrewdriver(action_scale=0.01)
    assert screwdriver.max_step == (0.002, 0.01)
    obs = screwdriver_obs(2, 0.0)
    screwdriver.reset(obs)
    before_pos, before_rot = screwdriver.cmd_pos.copy(), screwdriver.cmd_rot.copy()
    actions = screwdriver(obs)
    np.testing.assert_allclose(actions[:, 0:3] * 0.01, screwdriver.cmd_pos - before_pos, atol=1e-7)
    rotated = rotvec_to_matrix(actions[:, 3:6].astype(np.float64) * 0.01) @ before_rot
    np.testing.assert_allclose(rotated, screwdriver.cmd_rot, atol=1e-6)


def test_screwdriving_demonstrator_seats_the_bolt_in_the_examples_envs():
    """The demonstrator acts in the examples' action units (``TASK_OPTIONS``' action_scale) on
    their scaled observations (``OBSERVATION_SCALES``)."""
    task = "Screwdriving-v0"
    env = make_env(task, broken=False, num_envs=2, seed=0, device="cpu")
    act = in_task_units(demonstrator(task, TASK_OPTIONS[task]), env)
    obs, starts = env.reset(), np.ones(2, dtype=bool)
    for _ in range(env.task.config.episode_steps - 1):
        obs, _, starts, infos = env.step(act(obs, starts))
    assert [info["progress"] for info in infos] == [1.0, 1.0]
    env.close()


def test_screwdriving_observations_are_scaled_everywhere_the_agent_sees_them():
    """Resets, steps and terminal observations carry the socket offset in cm and the seat offset
    in mm; unscaling gives the task's own observations back."""
    from newton_tasks import make_vec_env

    task = "Screwdriving-v0"
    options = {**TASK_OPTIONS[task], "episode_steps": 2}
    raw = make_vec_env(task, num_envs=2, device="cpu", seed=3, **options)
    scaled = ScaledObservation(make_vec_env(task, num_envs=2, device="cpu", seed=3, **options),
                               OBSERVATION_SCALES[task])
    factor = np.ones(24, np.float32)
    factor[0:3], factor[9:12] = 100.0, 1000.0
    np.testing.assert_allclose(scaled.reset()["state"], raw.reset()["state"] * factor, rtol=1e-6)
    for _ in range(2):
        action = np.zeros((2, 7), np.float32)
        (obs, _, dones, infos), (raw_obs, _, _, raw_infos) = scaled.step(action), raw.step(action)
        np.testing.assert_allclose(obs["state"], raw_obs["state"] * factor, rtol=1e-6)
        np.testing.assert_allclose(scaled.unscale(obs)["state"], raw_obs["state"], rtol=1e-6)
    assert dones.all()
    np.testing.assert_allclose(infos[0]["terminal_observation"]["state"],
                               raw_infos[0]["terminal_observation"]["state"] * factor, rtol=1e-6)
    np.testing.assert_allclose(obs["proprio"], raw_obs["proprio"])
    assert scaled.observation_space["state"].shape == (24,)
    with pytest.raises(ValueError, match="bad observation scale span"):
        ScaledObservation(raw, {"state": ((0, 30, 2.0),)})
    raw.close()
    scaled.close()


def test_in_task_units_leaves_a_demonstrator_alone_where_nothing_is_scaled():
    def shown(obs, episode_starts):
        return obs

    assert in_task_units(shown, make_env("PointReach", broken=False, num_envs=1)) is shown


def test_pretrain_task_options_reach_the_env_and_are_part_of_the_runs_settings(tmp_path):
    """``--option`` values train the env, are stored as the run folder's JSON holds them, resume
    the run when given again, and refuse to resume it when they differ."""
    from experiments.pretraining import pretrain
    from sb3_dreamer.checkpoint import RunFolder

    protocol = dataclasses.replace(
        CPU, model=dict(size="debug", batch_size=4, batch_length=16, train_ratio=16.0, compile=False,
                        buffer_size=2_000))
    run = RunFolder(tmp_path / "run")
    options = {"track_attitude": True, "target_step": (0.02, 0.08)}
    model = pretrain(protocol, "OrbitalNavigation-v0", steps=100, num_envs=2, seed=0, run=run, checkpoint_every=100,
                     options=options)
    assert model.env.get_attr("config")[0].target_step == (0.02, 0.08)
    assert run.latest().metadata["options"] == {"track_attitude": True, "target_step": [0.02, 0.08]}
    resumed = pretrain(protocol, "OrbitalNavigation-v0", steps=120, num_envs=2, seed=0, run=run, resume_run=True,
                       options=options)
    assert resumed.num_timesteps == 120
    with pytest.raises(ValueError, match="started with"):
        pretrain(protocol, "OrbitalNavigation-v0", steps=140, num_envs=2, seed=0, run=run, resume_run=True)
