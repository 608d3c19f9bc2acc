"""DreamerV3 on a Newton task: the two packages meet only at the SB3 VecEnv interface."""

import numpy as np

from newton_tasks import make_vec_env
from sb3_dreamer import DreamerV3
from tests.conftest import TEST_KWARGS


def test_dreamer_trains_and_adapts_on_orbital_navigation():
    env = make_vec_env("OrbitalNavigation-v0", num_envs=4, device="cpu", seed=0, episode_steps=40)
    model = DreamerV3("MultiInputPolicy", env, seed=0, **TEST_KWARGS)
    model.learn(200)
    assert model._n_updates > 0 and model.replay_buffer.data["is_last"].any()  # truncations stored
    assert set(model.policy.obs_specs) == {"state", "proprio"}
    env.set_degradation("thruster_failure")
    model.reward_free_adapt(env, minutes=40 * env.control_dt / 60)  # 40 steps of one world each
    assert len(model.adaptation_replay) == 4 * 40 + 4  # one terminal record per world
    assert all(np.isfinite(p.detach().numpy()).all() for p in model.policy.parameters())
