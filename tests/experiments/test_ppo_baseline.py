"""experiments/ppo_baseline.py: task options reach the env, the policy is scored on both robots, and
bad arguments are refused (no learning asserted: a short run only)."""

from __future__ import annotations

import csv

import pytest

from experiments import ppo_baseline
from experiments.cli import task_option
from experiments.tasks import make_env


def test_task_options_are_python_literals_and_reach_the_env():
    assert task_option("target_step=(0.02, 0.08)") == ("target_step", (0.02, 0.08))
    env = make_env("OrbitalNavigation-v0", broken=False, num_envs=1, seed=0, device="cpu", target_step=(0.02, 0.08))
    assert env.task.config.target_step == (0.02, 0.08)
    env.close()
    with pytest.raises(ValueError, match="PointReach takes no task options"):
        make_env("PointReach", broken=False, target_step=(0.02, 0.08))


@pytest.mark.parametrize("text", ["target_step", "=1", "target_step=(0.02,", "2x=1"])
def test_malformed_options_are_refused(text):
    with pytest.raises(Exception, match="--option"):
        task_option(text)


def test_a_short_run_on_the_broken_robot_scores_both_robots_into_the_csv(tmp_path, capsys):
    out = tmp_path / "ppo.csv"
    args = ["--steps", "128", "--worlds", "2", "--n-steps", "64", "--eval-worlds", "2", "--broken",
            "--option", "episode_steps=20", "--csv", str(out)]
    ppo_baseline.main(args)
    ppo_baseline.main([*args[:-2], "--seed", "1", "--csv", str(out)])
    rows = list(csv.DictReader(out.open()))
    assert [r["seed"] for r in rows] == ["0", "1"] and {r["trained_on"] for r in rows} == {"broken"}
    assert rows[0]["options"] == "{'episode_steps': 20}"
    for row in rows:
        for key in ("ppo_nominal", "ppo_broken", "zero_nominal", "zero_broken"):
            assert 0.0 <= float(row[key]) <= 1.0, (key, row)
    assert "trained on the broken robot" in capsys.readouterr().out


def test_non_positive_counts_are_refused(capsys):
    with pytest.raises(SystemExit):
        ppo_baseline.main(["--steps", "0"])
    assert "must be a positive integer" in capsys.readouterr().err


def test_task_baselines_pass_their_options_to_every_env(monkeypatch):
    from experiments import task_baselines

    seen = []

    def fake_score(task_id, policy, degradation, worlds, seed, overrides):
        seen.append((degradation, overrides))
        return 0.5

    monkeypatch.setattr(task_baselines, "score", fake_score)
    scores = task_baselines.reference_scores("PlanetaryTraversal-v0", 2, 0, names=("scripted", "degraded"),
                                             episode_steps=50, options={"seized_steer_angle": None})
    assert scores == {"scripted": 0.5, "degraded": 0.5}
    expected = {"decimation": 8, "episode_steps": 50, "proprio": "joints", "seized_steer_angle": None}
    assert seen == [(None, expected), ("wheel_failure", expected)]
