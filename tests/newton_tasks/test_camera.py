"""The camera observation of a NewtonVecEnv (``camera=(width, height)``, ``newton_tasks.camera``)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from newton_tasks import make_vec_env
from newton_tasks.render import Renderer
from sb3_dreamer import DreamerV3, presets

ORBITAL = "OrbitalNavigation-v0"
CAMERA = {"num_envs": 3, "device": "cpu", "randomize": False, "seed": 0, "camera": (16, 12)}


def _actions(env, steps: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1.0, 1.0, (steps, env.num_envs, *env.action_space.shape)).astype(
        np.float32)


@pytest.fixture(scope="module")
def short_episodes():
    env = make_vec_env(ORBITAL, episode_steps=5, **CAMERA)
    yield env
    env.close()


def test_every_world_is_rendered_on_each_step_as_the_renderer_draws_it(short_episodes):
    env = short_episodes
    assert env.observation_space["image"].shape == (12, 16, 3) and env.observation_space["image"].dtype == np.uint8
    renderer = Renderer(env.model, 16, 12)
    obs = env.reset()
    for actions in _actions(env, 4):
        expected = np.stack([renderer.render(env._state, w, *env._camera.viewpoints[w]) for w in range(env.num_envs)])
        assert obs["image"].shape == (3, 12, 16, 3) and np.array_equal(obs["image"], expected)
        obs, *_ = env.step(actions)
    assert obs["image"].std() > 0


def test_the_terminal_image_is_the_last_frame_of_the_episode(short_episodes):
    """An episode of 5 steps ends on the image that an episode of 50 shows after the same 5 steps."""
    longer = make_vec_env(ORBITAL, episode_steps=50, **CAMERA)
    for env in (short_episodes, longer):
        env.seed(0)
        env.reset()
    for actions in _actions(longer, 5):
        obs, _, dones, infos = short_episodes.step(actions)
        reference, *_ = longer.step(actions)
    assert dones.all()
    terminal = np.stack([info["terminal_observation"]["image"] for info in infos])
    assert np.array_equal(terminal, reference["image"])
    assert not np.array_equal(obs["image"], reference["image"])  # the new episodes' first frames
    longer.close()


def test_pixels_and_proprioception_feed_a_multi_input_dreamer(short_episodes):
    model = DreamerV3("MultiInputPolicy", short_episodes, buffer_size=600, seed=0, **{**presets.CPU, "size": "debug"})
    assert model.policy.world_model.encoder.image_keys == ["image"]
    assert model.replay_buffer.data["image"].dtype == torch.uint8
    model.learn(10)
    assert model.replay_buffer.data["image"][:, :10].float().std() > 0


@pytest.mark.parametrize(("camera", "error"), [((0, 16), ValueError), ("64", TypeError), ((16,), TypeError)])
def test_a_bad_camera_size_is_refused(camera, error):
    with pytest.raises(error, match="camera"):
        make_vec_env(ORBITAL, num_envs=1, device="cpu", camera=camera)
