"""``experiments.reproduce_paper``: finished parts are kept and reported whichever run made them,
recovery is scored against the privileged gain, each agent adapts with its own freeze and anchor,
and its options are checked."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import reproduce_paper as reproduce
from experiments.adaptation import CHECKPOINTS
from sb3_dreamer.evaluation import ProgressCallback, ProgressTracker

CHECKPOINT = CHECKPOINTS / "PointReach.zip"


def test_reproduce_paper_keeps_finished_parts_and_scores_recovery(tmp_path, monkeypatch):
    calls = []

    def make() -> dict:
        calls.append(1)
        return {"minutes": [1.0], "progress": [0.5], "final": [0.5, 0.7]}

    part = tmp_path / "parts" / "Task_agent_seed0.json"
    first = reproduce.cached(part, make)
    assert reproduce.cached(part, make) == first and len(calls) == 1, "a finished part must not run again"

    final = {"zero-shot": {0: 0.2, 1: 0.4, 2: 0.3, 3: 0.5}, "privileged": {0: 0.6, 1: 0.8, 3: 0.52},
             "reward-free": {0: 0.4, 1: 0.4, 3: 0.3}}
    fractions = reproduce.recovery(final, "reward-free")  # seed 2 unfinished; on seed 3 the failure barely hurts
    assert fractions.keys() == {0, 1, 3} and fractions[0] == pytest.approx(0.5) and fractions[1] == pytest.approx(0.0)
    assert np.isnan(fractions[3])
    results = {agent: {s: {"final": [v]} for s, v in by_seed.items()} for agent, by_seed in final.items()}
    lines = "\n".join(reproduce.summarize("OrbitalNavigation-v0", results))
    assert "recovery of reward-free, \"dynamics\" (paper): 0.25 of the privileged gain" in lines
    assert "| zero-shot | 4 | 0.350 +- 0.112 |" in lines


@pytest.mark.parametrize("agent, freeze, anchor", [("reward-free", "dynamics", 0.0),
                                                    ("reward-free-anchored", "anchored", 0.0),
                                                    ("reward-free-policy-anchor", "dynamics", 10.0),
                                                    ("reward-free-anchored-policy-anchor", "anchored", 10.0),
                                                    ("privileged", "all", 0.0)])
def test_reproduce_paper_agents_adapt_with_their_freeze_and_anchor(agent, freeze, anchor, monkeypatch):
    """Each adapting agent of the comparison reaches ``adapt`` with its own freeze, and only the
    policy-anchored one with the protocol's anchor weight."""
    protocol = reproduce.PROTOCOLS["quick"]
    calls = []

    def fake_adapt(model, env, protocol_, mode, freeze=None, policy_anchor=0.0):
        calls.append((mode, freeze, policy_anchor))
        progress = ProgressCallback()
        progress.tracker = ProgressTracker(1, 0.1)
        return progress

    monkeypatch.setattr(reproduce, "load_for_adaptation", lambda *args: (None, None))
    monkeypatch.setattr(reproduce, "adapt", fake_adapt)
    monkeypatch.setattr(reproduce, "evaluation_env", lambda *args: None)
    monkeypatch.setattr(reproduce, "evaluate_progress", lambda model, env, episodes: np.full(episodes, 0.5))
    result = reproduce.run_agent(protocol, "PointReach", CHECKPOINT, 0, agent, "cpu", 2)
    mode = "privileged" if agent == "privileged" else "reward-free"
    assert calls == [(mode, freeze, anchor)] and protocol.policy_anchor == 10.0
    assert result["final"] == [0.5, 0.5]


def test_reproduce_paper_reports_every_finished_part_whichever_run_made_it(tmp_path, monkeypatch, capsys):
    """A run of one task or agent must not drop the others' rows from the CSVs (it used to write only
    its own), and seeds sort numerically."""
    with pytest.raises(SystemExit, match="no finished parts"):
        reproduce.main(["--preset", "quick", "--out", str(tmp_path), "--report"])
    part = {"minutes": [0.5, 1.0], "progress": [0.4, 0.6], "final": [0.5, 0.7], "wall_s": 1.0}
    for name in ("PointReach_nominal_seed0", "PointReach_reward-free_seed10", "PointReach_reward-free_seed2",
                 "PointReach_reward-free-anchored_seed0", "OrbitalNavigation-v0_zero-shot_seed1"):
        reproduce.cached(tmp_path / "parts" / f"{name}.json", lambda: part)
    results = reproduce.finished_parts(tmp_path)
    assert set(results) == {"OrbitalNavigation-v0", "PointReach"}
    assert list(results["PointReach"]) == ["nominal", "reward-free", "reward-free-anchored"]
    assert list(results["PointReach"]["reward-free"]) == [2, 10]
    reproduce.main(["--preset", "quick", "--tasks", "PointReach", "--out", str(tmp_path), "--report"])
    summary = (tmp_path / "summary.csv").read_text()
    assert "OrbitalNavigation-v0,zero-shot,1" in summary and "PointReach,reward-free,10" in summary
    assert (tmp_path / "progress_OrbitalNavigation-v0.png").exists()


def test_reproduce_paper_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        reproduce.main(["--help"])
    assert exit_.value.code == 0
    assert "--preset" in capsys.readouterr().out


def test_reproduce_paper_refuses_non_positive_episodes(capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err
