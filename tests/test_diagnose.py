"""The examples' diagnostics: ``diagnose_reward.py`` (the frozen reward head beside the real reward) on
the shipped PointReach agent, ``diagnose_screwdriving.py`` on an untrained screwdriving agent."""

from __future__ import annotations

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))

from adapt import CHECKPOINTS
from diagnose_reward import reward_reading


def test_reward_head_reading_tracks_the_nominal_robot_and_shows_the_broken_one():
    def read(broken: bool, still: bool) -> dict[str, float]:
        return reward_reading(CHECKPOINTS / "PointReach.zip", "PointReach", broken, still, worlds=4, steps=60, seed=0)

    nominal, still = read(False, False), read(False, True)
    assert abs(nominal["predicted"] - nominal["reward"]) < 0.05 and nominal["gap"] < 0.15  # measured 0.011, 0.073
    assert still == read(True, True)  # a still point does not use its (reversed) motor
    broken = read(True, False)
    assert broken["reward"] < still["reward"] - 1.0 and broken["progress"] < 0.2  # it drives away


def test_adaptation_env_is_the_broken_robot_unless_asked_for_the_nominal_one():
    from adapt import adaptation_env

    for broken, gain in ((True, -0.3), (False, 0.3)):
        env = adaptation_env("PointReach", seed=0, broken=broken)
        assert env.num_envs == 1 and env.get_attr("gain")[0] == gain and not env.get_attr("randomize")[0]


def test_screwdriving_diagnosis_compares_the_actor_with_the_scripted_screwdriver():
    from diagnose_screwdriving import TASK, closed_loop, teacher_forced_gap
    from pretrain import policy_for
    from tasks import make_env

    from sb3_dreamer import DreamerV3, presets

    env = make_env(TASK, broken=False, num_envs=1, seed=0)
    model = DreamerV3(policy_for(env.observation_space), env, seed=0, **presets.CPU)
    gap, size, scripted = teacher_forced_gap(model, worlds=1)
    assert gap.shape == size.shape == (7,) and size[6] == 1.0  # the bit command is always +-1
    assert scripted.tolist() == [1.0]  # the scripted screwdriver seats the bolt while the agent watches
    distance, progress = closed_loop(model, worlds=1, times=(0, 148))
    assert distance.shape == (2,) and (distance > 0.0).all() and progress.tolist() == [0.0]  # untrained
    env.close()
