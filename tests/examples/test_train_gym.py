"""``examples/train_gym.py``: its options, and a short run on Pendulum that evaluates and saves."""

from __future__ import annotations

import gymnasium as gym
import pytest

from sb3_dreamer import DreamerV3
from tests.example_scripts import load_example

train_gym = load_example("train_gym")


def test_train_gym_has_help(monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["train_gym.py", "--help"])
    with pytest.raises(SystemExit) as exit_:
        train_gym.main()
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "--progress-bar" in out


def test_train_gym_refuses_non_positive_steps(monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["train_gym.py", "--steps", "0"])
    with pytest.raises(SystemExit):
        train_gym.main()
    assert "--steps: must be a positive integer, got 0" in capsys.readouterr().err


def test_a_short_run_reports_its_return_and_saves(monkeypatch, capsys, tmp_path):
    save = tmp_path / "pendulum.zip"
    monkeypatch.setattr("sys.argv", ["train_gym.py", "--env", "Pendulum-v1", "--preset", "cpu", "--steps", "100",
                                     "--eval-episodes", "1", "--device", "cpu", "--threads", "1", "--save", str(save)])
    train_gym.main()
    assert "Pendulum-v1: mean return" in capsys.readouterr().out
    assert DreamerV3.load(save, env=gym.make("Pendulum-v1")).num_timesteps == 100
