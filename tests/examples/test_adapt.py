"""``examples/adapt.py``: its options, bad arguments refused, and a short reward-free adaptation of
the shipped toy agent saved to ``--out``."""

from __future__ import annotations

import pytest

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from tests.example_scripts import load_example

adapt = load_example("adapt")


def test_adapt_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        adapt.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "--progress-bar" in out and "--mode" in out


def test_adapt_refuses_non_positive_episodes(capsys):
    with pytest.raises(SystemExit):
        adapt.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err


def test_a_short_adaptation_of_the_shipped_toy_agent_prints_both_scores_and_saves(tmp_path, capsys):
    out = tmp_path / "adapted.zip"
    adapt.main(["--preset", "quick", "--minutes", "0.1", "--episodes", "2", "--device", "cpu", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "PointReach with reversed_motor, reward-free adaptation for 0.1 minutes (60 steps" in printed
    assert "progress zero-shot" in printed and "progress adapted" in printed
    assert DreamerV3.load(out, env=PointReach()).num_timesteps > 0
