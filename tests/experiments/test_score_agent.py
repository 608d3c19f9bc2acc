"""``python -m experiments.score_agent``: the failure checks' scores and ratios for one agent (CPU)."""

from __future__ import annotations

import pytest

from experiments import score_agent
from experiments.adaptation import CHECKPOINTS


def test_scores_the_shipped_orbital_agent_beside_its_references(capsys):
    result = score_agent.main([str(CHECKPOINTS / "OrbitalNavigation-v0.zip"), "--task", "OrbitalNavigation-v0",
                               "--worlds", "2", "--option", "episode_steps=30"])
    assert 0.0 <= result["broken"] <= 1.0 and 0.0 < result["nominal"] <= 1.0
    assert result["zero-shot / nominal"] == pytest.approx(result["broken"] / result["nominal"])
    assert result["failure-aware / nominal"] == pytest.approx(result["aware"] / result["nominal"])
    assert "zero-shot / nominal" in capsys.readouterr().out


def test_refuses_a_missing_checkpoint(tmp_path, capsys):
    with pytest.raises(SystemExit):
        score_agent.main([str(tmp_path / "nothing.zip"), "--task", "OrbitalNavigation-v0"])
    assert "no saved agent at" in capsys.readouterr().err
