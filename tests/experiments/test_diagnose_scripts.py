"""The diagnostic scripts: ``experiments.diagnose_reward`` (the frozen reward head beside the real
reward) on the shipped PointReach agent, ``experiments.diagnose_screwdriving`` on an untrained
screwdriving agent, and ``experiments.diagnose_world_model``'s options. The library's diagnostics
(``sb3_dreamer.diagnostics``) are tested in ``tests/sb3_dreamer/test_diagnostics.py``."""

from __future__ import annotations

import pytest

from experiments.adaptation import CHECKPOINTS
from experiments.diagnose_reward import reward_reading


def test_reward_head_reading_tracks_the_nominal_robot_and_shows_the_broken_one():
    def read(broken: bool, behaviour: str) -> dict[str, float]:
        return reward_reading(CHECKPOINTS / "PointReach.zip", "PointReach", broken, behaviour, worlds=4, steps=60,
                              seed=0)

    nominal, still = read(False, "policy"), read(False, "still")
    assert abs(nominal["predicted"] - nominal["reward"]) < 0.05 and nominal["gap"] < 0.15  # measured 0.011, 0.073
    assert still == read(True, "still")  # a still point does not use its (reversed) motor
    broken = read(True, "policy")
    assert broken["reward"] < still["reward"] - 1.0 and broken["progress"] < 0.2  # it drives away


def test_screwdriving_diagnosis_compares_the_actor_with_the_scripted_screwdriver():
    from experiments.diagnose_screwdriving import TASK, closed_loop, teacher_forced_gap
    from experiments.pretraining import policy_for
    from experiments.tasks import make_env
    from sb3_dreamer import DreamerV3, presets

    env = make_env(TASK, broken=False, num_envs=1, seed=0)
    model = DreamerV3(policy_for(env.observation_space), env, seed=0, **presets.CPU)
    gap, size, scripted = teacher_forced_gap(model, worlds=1)
    assert gap.shape == size.shape == (7,) and size[6] == 1.0  # the bit command is always +-1
    assert scripted.tolist() == [1.0]  # the scripted screwdriver seats the bolt while the agent watches
    distance, progress, placement = closed_loop(model, worlds=1, times=(0, 148))
    assert distance.shape == (2,) and (distance > 0.0).all() and progress.tolist() == [0.0]  # untrained
    assert placement["offset"][0] ** 2 + placement["depth"][0] ** 2 <= distance[1] ** 2 * (1 + 1e-6)
    assert 0.0 <= placement["tilt"][0] <= 90.0
    env.close()


def test_diagnose_world_model_has_help(capsys):
    from experiments import diagnose_world_model

    with pytest.raises(SystemExit) as exit_:
        diagnose_world_model.main(["--help"])
    assert exit_.value.code == 0
    assert "--preset" in capsys.readouterr().out


def test_diagnose_reward_passes_the_task_options_to_every_env(monkeypatch, capsys):
    from experiments import diagnose_reward

    seen = []

    def fake_reading(checkpoint, task, broken, behaviour, worlds, steps, seed, options):
        seen.append((broken, behaviour, options))
        return {"reward": 0.0, "predicted": 0.0, "gap": 0.0, "progress": 0.0}

    monkeypatch.setattr(diagnose_reward, "reward_reading", fake_reading)
    diagnose_reward.main(["--task", "OrbitalNavigation-v0", "--option", "track_attitude=True"])
    options = {"track_attitude": True}
    assert seen == [(False, "policy", options), (False, "still", options), (False, "aware", options),
                    (True, "policy", options), (True, "still", options), (True, "aware", options)]


def test_the_failure_aware_reference_acts_in_the_reward_reading():
    """On the broken spacecraft the re-allocating controller tracks the target where zero action does not."""
    def read(behaviour: str) -> dict[str, float]:
        return reward_reading(CHECKPOINTS / "OrbitalNavigation-v0.zip", "OrbitalNavigation-v0", True, behaviour,
                              worlds=2, steps=60, seed=0)

    aware, still = read("aware"), read("still")
    assert aware["progress"] > still["progress"] + 0.3 and aware["reward"] > still["reward"], (aware, still)
    with pytest.raises(ValueError, match="behaviour must be one of"):
        read("parked")
