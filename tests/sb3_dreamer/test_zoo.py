"""RL Baselines3 Zoo support: ``python -m sb3_dreamer.zoo train/enjoy --algo dreamerv3`` end to end."""

from __future__ import annotations

import inspect
import pathlib

import gymnasium as gym
import pytest
import yaml

pytest.importorskip("rl_zoo3")

from rl_zoo3.utils import SimpleLinearSchedule

from sb3_dreamer import DreamerV3, zoo

TEST_HYPERPARAMS = pathlib.Path(__file__).with_name("zoo_hyperparams.yml")
#: Keys of a Zoo hyper-parameter entry that the Zoo consumes itself.
ZOO_KEYS = {"n_timesteps", "n_envs", "policy", "env_kwargs", "normalize", "frame_stack", "env_wrapper",
            "vec_env_wrapper", "callback", "monitor_kwargs"}


def train(folder: pathlib.Path, *extra: str) -> None:
    zoo.main(["train", "--algo", "dreamerv3", "--env", "Pendulum-v1", "--conf-file", str(TEST_HYPERPARAMS),
              "-f", str(folder), "--seed", "0", "--num-threads", "1", *extra])


@pytest.fixture(scope="module")
def zoo_run(tmp_path_factory) -> pathlib.Path:
    """300 steps of a tiny DreamerV3 through the Zoo, with an evaluation and the replay saved."""
    folder = tmp_path_factory.mktemp("zoo")
    train(folder, "--eval-freq", "150", "--eval-episodes", "1", "--save-replay-buffer")
    return folder


def test_zoo_trains_and_saves_dreamerv3(zoo_run):
    run = zoo_run / "dreamerv3" / "Pendulum-v1_1"
    model = DreamerV3.load(run / "Pendulum-v1.zip", device="cpu")
    assert model.num_timesteps == 300 and model._n_updates > 0
    assert model.size == "debug" and model.batch_length == 16 and model.learning_rate == 1e-3
    assert (run / "best_model.zip").exists()  # the Zoo's EvalCallback ran the recurrent predict
    assert (run / "replay_buffer.pkl").exists()


def test_zoo_enjoys_the_saved_agent(zoo_run, capsys):
    zoo.main(["enjoy", "--algo", "dreamerv3", "--env", "Pendulum-v1", "-f", str(zoo_run), "--exp-id", "1",
              "--no-render", "-n", "200", "--seed", "0", "--num-threads", "1"])
    out = capsys.readouterr().out
    assert "Episode Reward" in out and "Episode Length 200" in out


def test_zoo_continues_a_trained_agent_with_its_replay(zoo_run):
    first = zoo_run / "dreamerv3" / "Pendulum-v1_1"
    before = DreamerV3.load(first / "Pendulum-v1.zip", device="cpu")._n_updates
    train(zoo_run, "-i", str(first / "Pendulum-v1.zip"), "-n", "64", "--eval-freq", "-1")
    model = DreamerV3.load(zoo_run / "dreamerv3" / "Pendulum-v1_2" / "Pendulum-v1.zip", device="cpu")
    # The Zoo restarts the step counter; the loaded replay lets updates start at once.
    assert model.num_timesteps == 64 and model._n_updates > before


def test_zoo_env_options_work_with_dreamerv3(tmp_path):
    # Several envs, VecNormalize, frame stacking and checkpoints, as the Zoo sets them up.
    train(tmp_path, "-n", "96", "--eval-freq", "-1", "--save-freq", "64",
          "--hyperparams", "n_envs:2", "normalize:True", "frame_stack:2")
    run = tmp_path / "dreamerv3" / "Pendulum-v1_1"
    model = DreamerV3.load(run / "Pendulum-v1.zip", device="cpu")
    assert model.n_envs == 2 and model.observation_space.shape == (6,) and model._n_updates > 0
    assert (run / "Pendulum-v1" / "vecnormalize.pkl").exists() and (run / "rl_model_64_steps.zip").exists()


def test_a_trained_agent_with_other_shapes_is_refused(zoo_run, tmp_path):
    other = tmp_path / "other.yml"
    entry = yaml.safe_load(TEST_HYPERPARAMS.read_text())
    entry["Pendulum-v1"]["size"] = "size1m"
    other.write_text(yaml.safe_dump(entry))
    agent = zoo_run / "dreamerv3" / "Pendulum-v1_1" / "Pendulum-v1.zip"
    with pytest.raises(ValueError, match="has size 'debug', the hyper-parameters say 'size1m'"):
        zoo.main(["train", "--algo", "dreamerv3", "--env", "Pendulum-v1", "--conf-file", str(other), "-f",
                  str(tmp_path), "-i", str(agent), "-n", "10", "--eval-freq", "-1"])


def test_what_dreamerv3_does_not_support_fails_clearly(tmp_path):
    with pytest.raises(TypeError, match="constant learning rate"):
        zoo.ZooDreamerV3("MlpPolicy", gym.make("Pendulum-v1"), learning_rate=SimpleLinearSchedule(1e-3))
    with pytest.raises(NotImplementedError, match="not supported for dreamerv3"):
        train(tmp_path, "-optimize", "--n-trials", "1", "-n", "10", "--n-jobs", "1")
    with pytest.raises(SystemExit, match=r"usage: python -m sb3_dreamer\.zoo"):
        zoo.main(["fly"])


def test_shipped_hyperparams_cover_the_reported_tasks_with_valid_arguments():
    import newton_tasks  # noqa: F401  (registers the newton_tasks/ ids)

    entries = yaml.safe_load(zoo.HYPERPARAMS.read_text())
    assert set(entries) == {"Pendulum-v1", "CartPole-v1", "newton_tasks/OrbitalNavigation-v0",
                            "newton_tasks/PlanetaryTraversal-v0", "newton_tasks/Screwdriving-v0"}
    accepted = set(inspect.signature(DreamerV3.__init__).parameters) | ZOO_KEYS
    for env_id, entry in entries.items():
        assert env_id in gym.registry, env_id
        assert set(entry) <= accepted, (env_id, set(entry) - accepted)
    for env_id in ("Pendulum-v1", "CartPole-v1"):  # built, so every value passes validation
        entry = {k: v for k, v in entries[env_id].items() if k not in ZOO_KEYS}
        zoo.ZooDreamerV3(entries[env_id]["policy"], gym.make(env_id), device="cpu", **entry)
