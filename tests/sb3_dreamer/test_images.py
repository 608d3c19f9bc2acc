"""Image observations: ``CnnPolicy`` and image keys of ``MultiInputPolicy`` (``sb3_dreamer.observations``,
``sb3_dreamer.cnn``): what learns, what is stored, what round-trips, and what is refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from experiments.toy import PixelPointReach
from sb3_dreamer import CnnPolicy, DreamerV3, MlpPolicy, MultiInputPolicy
from sb3_dreamer.diagnostics import collect_trajectories, open_loop_prediction
from sb3_dreamer.update import LossScales
from sb3_dreamer.world_model import Latent
from tests.conftest import TEST_KWARGS

#: The test preset with 4 x 16 batches and short imagination (one update per env step, about
#: 0.1 s on one core) and a small replay (a 16x16 image model's default 1 M steps take 0.8 GB).
IMAGE_KWARGS = {**TEST_KWARGS, "buffer_size": 2_000, "batch_size": 4, "batch_length": 16, "train_ratio": 64.0,
                "learning_starts": 32, "config": {**TEST_KWARGS["config"], "imag_last": 2, "imag_length": 5}}


class PixelsAndState(gym.ObservationWrapper):
    """PixelPointReach observed as a Dict of its image and the vector state (x, target)."""

    def __init__(self) -> None:
        super().__init__(PixelPointReach())
        self.observation_space = spaces.Dict({
            "camera": self.env.observation_space, "state": spaces.Box(-2.0, 2.0, (2,), np.float32)})

    def observation(self, image: np.ndarray) -> dict[str, np.ndarray]:
        return {"camera": image, "state": np.array([self.env.x, self.env.target], np.float32)}


@pytest.fixture(scope="module")
def image_model() -> DreamerV3:
    """CnnPolicy on 16x16 PixelPointReach after 150 env steps (about 120 updates)."""
    model = DreamerV3("CnnPolicy", PixelPointReach(), seed=0, **IMAGE_KWARGS)
    model.learn(150)
    return model


@pytest.fixture(scope="module")
def mixed_model() -> DreamerV3:
    """MultiInputPolicy on the image and the vector state after 50 env steps (about 20 updates)."""
    model = DreamerV3("MultiInputPolicy", PixelsAndState(), seed=0, **IMAGE_KWARGS)
    model.learn(50)
    return model


def _reconstruction_error(model: DreamerV3, batch: dict[str, torch.Tensor]) -> float:
    """The world model's image reconstruction loss on ``batch``, from zero start latents."""
    wm, size = model.policy.world_model, model.policy.model_size
    n = batch["action"].shape[0]
    start = Latent(torch.zeros(n, size.deter), torch.zeros(n, size.stoch, size.classes))
    seq = {k: v[:, 1:] for k, v in batch.items() if k not in ("deter", "stoch", "action", "demonstrated")}
    with torch.no_grad():
        out = wm.loss(seq, start, batch["action"][:, :-1], {**LossScales().world_model(), "rew": 0.0, "con": 0.0})
    return float(out.metrics["loss_rec"])


def test_pixels_train_through_learn_and_reconstruction_falls_well_below_an_untrained_model(image_model):
    batch, _ = image_model.replay_buffer.sample(8, image_model.batch_length + 1)
    untrained = DreamerV3("CnnPolicy", PixelPointReach(), seed=0, **IMAGE_KWARGS)
    trained_error, untrained_error = _reconstruction_error(image_model, batch), _reconstruction_error(untrained, batch)
    assert image_model._n_updates >= 100
    assert trained_error < 0.25 * untrained_error, (trained_error, untrained_error)


def test_images_are_stored_as_uint8_channel_first(image_model):
    stored = image_model.replay_buffer.data["observation"]
    assert stored.dtype == torch.uint8 and stored.shape[2:] == (3, 16, 16)
    assert image_model.replay_buffer.bytes_per_step < 16 * 16 * 3 + 4 * 200  # the image is 1 byte per pixel
    env = PixelPointReach()
    image, _ = env.reset(seed=0)
    tensor = image_model.policy.obs_as_tensors(image)
    assert tensor["observation"].dtype == torch.uint8
    assert torch.equal(tensor["observation"][0], torch.as_tensor(image).permute(2, 0, 1))


@pytest.mark.parametrize("fixture", ["image_model", "mixed_model"])
def test_save_load_is_bit_exact_and_acts_the_same(fixture, request, tmp_path):
    model = request.getfixturevalue(fixture)
    env = PixelPointReach() if fixture == "image_model" else PixelsAndState()
    model.save(tmp_path / "model")
    loaded = DreamerV3.load(tmp_path / "model", env=env)
    for (name, a), b in zip(model.policy.state_dict().items(), loaded.policy.state_dict().values()):
        assert torch.equal(a, b), name
    obs, _ = env.reset(seed=3)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_open_loop_prediction_decodes_images_in_their_stored_range(image_model):
    trajectories = collect_trajectories(image_model, PixelPointReach(), length=8, sequences=2)
    prediction = open_loop_prediction(image_model, trajectories, context=4, horizon=4)
    predicted = prediction.predicted["observation"]
    assert predicted.shape == (2, 8, 3, 16, 16) and 0.0 <= predicted.min() and predicted.max() <= 255.0
    assert prediction.error["observation"].shape == (4,)


def test_a_replay_of_other_dtypes_is_refused(tmp_path):
    image_model = DreamerV3("CnnPolicy", PixelPointReach(), seed=0, **IMAGE_KWARGS)
    image_model.save_replay_buffer(tmp_path / "replay.pt")
    float_env = PixelPointReach()
    float_env.observation_space = spaces.Box(0.0, 1.0, (3, 16, 16), np.float32)
    float_model = DreamerV3("CnnPolicy", float_env, seed=0, **IMAGE_KWARGS)
    with pytest.raises(ValueError, match=r"torch\.uint8"):
        float_model.load_replay_buffer(tmp_path / "replay.pt")


def test_replay_save_load_keeps_the_uint8_images(image_model, tmp_path):
    image_model.save_replay_buffer(tmp_path / "replay.pt")
    other = DreamerV3("CnnPolicy", PixelPointReach(), seed=1, **IMAGE_KWARGS)
    other.load_replay_buffer(tmp_path / "replay.pt")
    for key, value in image_model.replay_buffer.data.items():
        assert other.replay_buffer.data[key].dtype == value.dtype and torch.equal(other.replay_buffer.data[key], value)


def test_mixed_dict_encodes_images_with_the_cnn_and_vectors_with_the_mlp(mixed_model):
    encoder = mixed_model.policy.world_model.encoder
    assert encoder.image_keys == ["camera"] and encoder.vector_keys == ["state"]
    assert mixed_model.replay_buffer.data["camera"].dtype == torch.uint8
    assert mixed_model.replay_buffer.data["state"].dtype == torch.float32


def test_channel_first_and_channel_last_build_the_same_shapes_and_act_alike():
    last = CnnPolicy(spaces.Box(0, 255, (16, 16, 3), np.uint8), spaces.Box(-1, 1, (1,)), size="debug")
    first = CnnPolicy(spaces.Box(0, 255, (3, 16, 16), np.uint8), spaces.Box(-1, 1, (1,)), size="debug")
    assert {k: v.shape for k, v in last.state_dict().items()} == {k: v.shape for k, v in first.state_dict().items()}
    image = np.random.default_rng(0).integers(0, 256, (2, 16, 16, 3), dtype=np.uint8)
    action_last, _ = last.predict(image, deterministic=True)
    action_transposed, _ = last.predict(image.transpose(0, 3, 1, 2), deterministic=True)
    assert np.array_equal(action_last, action_transposed)
    single, _ = last.predict(image[0].transpose(2, 0, 1), deterministic=True)
    assert single.shape == (1,) and np.array_equal(single, action_last[0])


def test_a_float_image_in_unit_range_encodes_as_its_uint8_original():
    torch.manual_seed(0)
    as_uint8 = CnnPolicy(spaces.Box(0, 255, (3, 16, 16), np.uint8), spaces.Box(-1, 1, (1,)), size="debug")
    torch.manual_seed(0)
    as_float = CnnPolicy(spaces.Box(0.0, 1.0, (3, 16, 16), np.float32), spaces.Box(-1, 1, (1,)), size="debug")
    image = np.random.default_rng(0).integers(0, 256, (2, 3, 16, 16), dtype=np.uint8)
    tokens_uint8 = as_uint8.world_model.encoder(as_uint8.obs_as_tensors(image))
    tokens_float = as_float.world_model.encoder(as_float.obs_as_tensors(image.astype(np.float32) / 255))
    torch.testing.assert_close(tokens_uint8, tokens_float)


def test_stages_follow_the_resolution_up_to_the_recipes_four():
    for side, stages in ((64, 4), (32, 3), (16, 2), (8, 1)):
        policy = CnnPolicy(spaces.Box(0, 255, (side, side, 1), np.uint8), spaces.Discrete(2), size="debug")
        convs = [m for m in policy.world_model.encoder.cnn.modules() if isinstance(m, torch.nn.Conv2d)]
        assert len(convs) == stages, side
        assert [c.out_channels for c in convs] == [4 * m for m in (2, 3, 4, 4)[:stages]]  # depth 4 x mults
        assert all(c.kernel_size == (5, 5) and c.stride == (2, 2) for c in convs)


def _dict(**entries) -> spaces.Dict:
    return spaces.Dict({"proprio": spaces.Box(-1, 1, (3,)), **entries})


BAD_SPACES = {
    "float beyond [0, 1]": (_dict(camera=spaces.Box(0.0, 255.0, (16, 16, 3), np.float32)), "'camera'.*float in"),
    "uint8 not [0, 255]": (_dict(camera=spaces.Box(0, 100, (16, 16, 3), np.uint8)), "'camera'.*uint8 in"),
    "channels in the middle": (_dict(camera=spaces.Box(0, 255, (16, 3, 16), np.uint8)), "'camera'.*middle"),
    "odd side": (_dict(camera=spaces.Box(0, 255, (15, 15, 3), np.uint8)), "'camera'.*even"),
    "too small": (_dict(camera=spaces.Box(0, 255, (4, 4, 1), np.uint8)), "'camera'.*at least 6"),
    "4-D": (_dict(camera=spaces.Box(0, 255, (2, 16, 16, 3), np.uint8)), "'camera'.*3-D image"),
    "two resolutions": (_dict(a=spaces.Box(0, 255, (16, 16, 3), np.uint8), b=spaces.Box(0, 255, (32, 32, 3), np.uint8)),
                        "different resolutions"),
}


@pytest.mark.parametrize("case", list(BAD_SPACES))
def test_a_bad_image_space_is_refused_naming_the_key(case):
    space, match = BAD_SPACES[case]
    with pytest.raises((ValueError, TypeError), match=match):
        MultiInputPolicy(space, spaces.Box(-1, 1, (1,)), size="debug")


def test_policies_refuse_the_other_kind_of_box():
    image, vector = spaces.Box(0, 255, (16, 16, 3), np.uint8), spaces.Box(-1, 1, (3,))
    with pytest.raises(ValueError, match="use CnnPolicy"):
        MlpPolicy(image, spaces.Discrete(2), size="debug")
    with pytest.raises(ValueError, match="use MlpPolicy"):
        CnnPolicy(vector, spaces.Discrete(2), size="debug")
    with pytest.raises(TypeError, match="MultiInputPolicy"):
        CnnPolicy(_dict(), spaces.Discrete(2), size="debug")


def test_bad_pixels_are_errors_naming_the_key():
    policy = CnnPolicy(spaces.Box(0.0, 1.0, (3, 16, 16), np.float32), spaces.Box(-1, 1, (1,)), size="debug")
    with pytest.raises(ValueError, match="'observation' has pixels in"):
        policy.predict(np.full((3, 16, 16), 2.0, np.float32))
    with pytest.raises(ValueError, match="'observation' holds non-finite"):
        policy.predict(np.full((3, 16, 16), np.nan, np.float32))
    with pytest.raises(ValueError, match="'observation' has shape"):
        policy.predict(np.zeros((3, 8, 8), np.float32))
    uint8 = CnnPolicy(spaces.Box(0, 255, (3, 16, 16), np.uint8), spaces.Box(-1, 1, (1,)), size="debug")
    with pytest.raises(ValueError, match="fractional"):
        uint8.predict(np.full((3, 16, 16), 0.5))


def test_reward_free_adaptation_keeps_the_image_encoder_frozen(image_model, tmp_path):
    image_model.save(tmp_path / "model")
    model = DreamerV3.load(tmp_path / "model", env=PixelPointReach())
    encoder = [p.detach().clone() for p in model.policy.world_model.encoder.parameters()]
    dynamics = [p.detach().clone() for p in model.policy.world_model.rssm.sequence_model.parameters()]
    model.reward_free_adapt(PixelPointReach(), steps=30, train_ratio=64.0, world_model_lr=1e-4)
    assert all(torch.equal(a, b) for a, b in zip(model.policy.world_model.encoder.parameters(), encoder))
    assert any(not torch.equal(a, b) for a, b in zip(model.policy.world_model.rssm.sequence_model.parameters(),
                                                      dynamics))
    assert model.adaptation_replay.data["observation"].dtype == torch.uint8
