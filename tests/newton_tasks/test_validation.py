"""Bad arguments, config fields and randomisation ranges are refused up front; per-world degradation
state is honest; closed envs refuse to run."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import newton_tasks  # noqa: F401  (registers the Gymnasium ids)
from newton_tasks import Randomization, make_vec_env
from newton_tasks.tasks.orbital_navigation import OrbitalNavigationConfig

ORBITAL = "OrbitalNavigation-v0"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"num_envs": 2.5}, r"num_envs must be an integer >= 1 and <= 1048576, got 2\.5"),
    ({"num_envs": 0}, r"num_envs must be an integer >= 1 and <= 1048576, got 0"),
    ({"num_envs": True}, r"num_envs must be an integer"),
    ({"num_envs": 10**7}, r"num_envs must be an integer >= 1 and <= 1048576, got 10000000"),
    ({"episode_steps": 0}, r"episode_steps must be an integer >= 1, got 0"),
    ({"physics_dt": 0}, r"physics_dt must be a finite number > 0\.0, got 0"),
    ({"physics_dt": math.nan}, r"physics_dt must be a finite number > 0\.0, got nan"),
    ({"decimation": 0}, r"decimation must be an integer >= 1, got 0"),
    ({"substeps": 1.5}, r"substeps must be an integer >= 1, got 1\.5"),
    ({"thrust": math.inf}, r"thrust must be a finite number, got inf"),
    ({"target_step": (0.01,)}, r"target_step must be a tuple of 2 items"),
    ({"track_attitude": 1}, r"track_attitude must be a bool, got 1"),
    ({"attitude_scale": 0.0}, r"attitude_scale must be a finite number > 0\.0, got 0\.0"),
    ({"device": "gpu"}, r"device must be one of .*'cpu'.*got 'gpu'"),
    ({"device": 0}, r"device must be a str, a torch.device or None, got 0"),
    ({"seed": -1}, r"seed must be an integer >= 0 and <= 4294967295, got -1"),
    ({"seed": 1.5}, r"seed must be an integer"),
    ({"degradation": 3}, r"degradation must be a name, a Degradation or None, got 3"),
    ({"capture_graph": "yes"}, r"capture_graph must be a bool, got 'yes'"),
    ({"render_mode": "human"}, r"render_mode must be None or 'rgb_array', got 'human'"),
    ({"randomize": {"mass_scale": (-1, -0.5)}}, r"mass_scale must be \(lo, hi\) .* 0\.0 < lo <= hi, got \(-1, -0\.5\)"),
])
def test_make_vec_env_refuses_bad_arguments_before_building(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        make_vec_env(ORBITAL, **{"device": "cpu", **kwargs})


@pytest.mark.parametrize("task_id", ["Screwdriving-v0", "PlanetaryTraversal-v0"])
def test_every_task_config_checks_the_timing_fields(task_id):
    with pytest.raises(ValueError, match=r"episode_steps must be an integer >= 1, got 0"):
        make_vec_env(task_id, device="cpu", episode_steps=0)
    with pytest.raises(ValueError, match=r"decimation must be an integer >= 1, got -2"):
        make_vec_env(task_id, device="cpu", decimation=-2)


def test_traversal_refuses_a_speed_tolerance_that_is_not_positive():
    with pytest.raises(ValueError, match=r"speed_tolerance must be a finite number > 0\.0, got 0\.0"):
        make_vec_env("PlanetaryTraversal-v0", device="cpu", speed_tolerance=0.0)


def test_task_configs_are_checked_when_made():
    with pytest.raises(ValueError, match="physics_dt"):
        OrbitalNavigationConfig(physics_dt=-0.01)
    with pytest.raises(ValueError, match="episode_steps"):
        OrbitalNavigationConfig().replace(episode_steps=-5)
    with pytest.raises(TypeError, match=r"task_id must be one of"):
        make_vec_env(None)
    assert OrbitalNavigationConfig().replace(target_step=[0.01, 0.02]).target_step == (0.01, 0.02)


@pytest.mark.parametrize(("term", "value"), [
    ("mass_scale", (-1, -0.5)), ("mass_scale", (0.0, 1.0)), ("mass_scale", (1.2, 0.8)),
    ("gravity_scale", (-0.1, 1.0)), ("gravity_scale", (1.0, math.inf)), ("friction", (math.nan, 1.0)),
    ("friction", (-0.2, 0.5)), ("friction", 0.5), ("gravity_tilt_deg", -1.0), ("gravity_tilt_deg", 270.0),
    ("com_shift", -0.01), ("com_shift", math.nan), ("push_interval", (0.0, 1.0)), ("wrench_interval", (2.0, 1.0)),
    ("push_linear", (0.1, -0.1, 0.0)), ("wrench_force", (1.0, 1.0)), ("wrench_torque", (math.inf, 0.0, 0.0)),
])
def test_randomisation_ranges_are_checked(term, value):
    with pytest.raises((TypeError, ValueError), match=rf"Randomization\.{term}"):
        Randomization().replace(**{term: value})


def test_valid_randomisation_ranges_pass_as_tuples_of_floats():
    r = Randomization().replace(mass_scale=[1, 1], gravity_tilt_deg=0, push_interval=(0.5, 0.5), friction=None,
                                wrench_force=[1, 2, 3])
    assert r.mass_scale == (1.0, 1.0) and r.wrench_force == (1.0, 2.0, 3.0) and r.friction is None
    assert hash(r) == hash(Randomization().replace(mass_scale=(1.0, 1.0), gravity_tilt_deg=0.0,
                                                   push_interval=(0.5, 0.5), friction=None,
                                                   wrench_force=(1.0, 2.0, 3.0)))


def test_bad_seeds_and_world_indices_are_refused(orbital_random):
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        orbital_random.seed(-3)
    with pytest.raises(TypeError, match=r"world index must be an integer, got 1\.5"):
        orbital_random.set_degradation("thruster_failure", worlds=[1.5])
    orbital_random.render_world = 16
    try:
        with pytest.raises(ValueError, match=r"render_world must be an integer >= 0 and <= 15, got 16"):
            orbital_random.render("rgb_array")
    finally:
        orbital_random.render_world = 0


def test_per_world_degradation_state_is_reported_per_world(orbital_thrusters):
    env = orbital_thrusters
    failure = env.task.degradations["thruster_failure"]
    try:
        env.set_degradation("thruster_failure", worlds=[4])
        assert env.world_degradations == (None,) * 4 + (failure,) + (None,) * 7
        with pytest.raises(ValueError, match="different degradations"):
            env.degradation  # noqa: B018
        env.set_degradation(None, worlds=[4])
        assert env.degradation is None
        env.set_degradation("thruster_failure")
        env.set_degradation(None, worlds=[0, 11])
        assert env.world_degradations == (None,) + (failure,) * 10 + (None,)
        env.set_degradation("thruster_failure", worlds=[0, 11])
        assert env.degradation == failure
    finally:
        env.set_degradation(None)
    assert env.degradation is None and env.world_degradations == (None,) * 12


def test_closed_env_refuses_to_run():
    env = make_vec_env(ORBITAL, num_envs=1, device="cpu", seed=0, episode_steps=5, render_mode="rgb_array")
    env.reset()
    env.close()
    assert env.closed
    for call in (env.reset, env.reset_torch, lambda: env.step(np.zeros((1, 12), np.float32)),
                 lambda: env.step_torch(torch.zeros(1, 12)), env.render, lambda: env.set_degradation(None)):
        with pytest.raises(RuntimeError, match="closed NewtonVecEnv"):
            call()
    env.close()  # closing twice is fine
    one = gym.make(f"newton_tasks/{ORBITAL}", episode_steps=5)
    one.reset(seed=0)
    one.close()
    with pytest.raises(RuntimeError, match="closed NewtonVecEnv"):
        one.step(np.zeros(12, np.float32))
