"""``experiments.reproduce_paper``: finished parts are kept and reported whichever run made them,
with intervals over seeds; recovery is scored against the privileged gain; each agent adapts with
its own freeze and anchor and is evaluated on the protocol's schedule; its options are checked."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import reproduce_paper as reproduce
from experiments.adaptation import CHECKPOINTS
from experiments.toy import PointReach
from sb3_dreamer.evaluation import EvaluationPoint

CHECKPOINT = CHECKPOINTS / "PointReach.zip"


def test_reproduce_paper_keeps_finished_parts_and_reports_intervals(tmp_path):
    calls = []

    def make() -> dict:
        calls.append(1)
        return {"format": reproduce.PART_FORMAT, "minutes": [1.0], "progress": [0.5], "final": [0.5, 0.7]}

    part = tmp_path / "parts" / "Task_agent_seed0.json"
    first = reproduce.cached(part, make, "cpu")
    assert reproduce.cached(part, make, "cpu") == first and len(calls) == 1, "a finished part must not run again"
    assert first["device"].startswith("cpu (") and first["device"] != "cpu ()", "a part says where it ran"

    final = {"zero-shot": {s: 0.2 + 0.01 * s for s in range(5)}}
    final["privileged"] = {s: v + 0.4 for s, v in final["zero-shot"].items()}
    final["reward-free"] = {s: v + 0.2 for s, v in final["zero-shot"].items() if s != 2}  # seed 2 unfinished
    results = {agent: {s: {"minutes": [0.0, 30.0, 60.0], "progress": [0.1, v + 0.1, v], "final": [v],
                           "device": "cuda (H100)" if s < 3 else "cpu (EPYC)"}
                       for s, v in by_seed.items()} for agent, by_seed in final.items()}
    lines = "\n".join(reproduce.summarize("OrbitalNavigation-v0", results))
    assert "| zero-shot | 5 | 0.220 [" in lines
    assert "| cuda (H100): 0, 1, 2; cpu (EPYC): 3, 4 |" in lines, "the table says which processor ran each seed"
    assert '| reward-free, "dynamics" (paper) | 0.200 [0.200, 0.200] | separable |' in lines
    assert '| reward-free, "dynamics" (paper) | 0.500 [' in lines  # the recovery fraction
    assert '| reward-free, "dynamics" (paper) | 3 | 0.530 (30.0) | 0.430 | 0.100 |' in lines  # peak, then decay
    assert '| reward-free, "dynamics" (paper) | **+0.30 [+0.30, +0.30]** | **+0.20 [+0.20, +0.20]** |' in lines, \
        "the gain over zero-shot at each evaluation"
    single = "\n".join(reproduce.summarize("OrbitalNavigation-v0", {**results, "reward-free-anchored": {
        0: {"minutes": [0.0, 30.0, 60.0], "progress": [0.1, 0.9, 0.9], "final": [0.9]}}}))
    assert '| reward-free, "anchored" (ours) | 0.700 (one seed) | one seed |' in single, "one seed separates nothing"
    assert '| reward-free, "anchored" (ours) | +0.70 (one seed) | +0.70 (one seed) |' in single
    assert '| reward-free, "anchored" (ours) | undefined (fewer than two seeds) |' in single
    noisy = {**results, "privileged": {s: {"minutes": [0.0, 60.0], "progress": [0.2, 0.2],
                                           "final": [0.2 + (0.3 if s % 2 else -0.3)]} for s in range(5)}}
    assert "undefined (the privileged gain's interval includes zero)" in "\n".join(
        reproduce.summarize("OrbitalNavigation-v0", noisy))


@pytest.mark.parametrize("agent, freeze, anchor", [("reward-free", "dynamics", 0.0),
                                                    ("reward-free-anchored", "anchored", 0.0),
                                                    ("reward-free-policy-anchor", "dynamics", 10.0),
                                                    ("reward-free-anchored-policy-anchor", "anchored", 10.0),
                                                    ("reward-free-frozen-world-model", "none", 0.0),
                                                    ("privileged", "all", 0.0)])
def test_reproduce_paper_agents_adapt_with_their_freeze_and_anchor(agent, freeze, anchor, monkeypatch):
    """Each adapting agent of the comparison reaches ``adapt`` with its own freeze, and only the
    policy-anchored one with the protocol's anchor weight."""
    protocol = reproduce.PROTOCOLS["quick"]
    calls = []

    def fake_adapt(model, env, protocol_, mode, freeze=None, policy_anchor=0.0, callbacks=()):
        calls.append((mode, freeze, policy_anchor))
        (evaluation,) = callbacks
        evaluation.points = [EvaluationPoint(0, 0.0, (0.1, 0.3)), EvaluationPoint(600, 1.0, (0.5, 0.5))]

    monkeypatch.setattr(reproduce, "load_for_adaptation", lambda *args: (None, PointReach()))
    monkeypatch.setattr(reproduce, "adapt", fake_adapt)
    result = reproduce.run_agent(protocol, "PointReach", CHECKPOINT, 0, agent, "cpu", 2)
    mode = "privileged" if agent == "privileged" else "reward-free"
    assert calls == [(mode, freeze, anchor)] and protocol.policy_anchor == 10.0
    assert result["final"] == [0.5, 0.5] and result["progress"] == [pytest.approx(0.2), 0.5]


def test_periodic_evaluations_are_on_fresh_worlds_of_the_broken_robot_on_the_protocols_schedule():
    protocol = reproduce.PROTOCOLS["quick"]
    evaluation = reproduce.periodic_evaluation(protocol, "PointReach", PointReach(), 0, "cpu", 20)
    assert evaluation.eval_env.num_envs == 20 and len(evaluation.due) == protocol.eval_points + 1
    assert evaluation.due[-1] == round(protocol.minutes * 60 / PointReach().control_dt)
    assert protocol.eval_points >= 8 and protocol.eval_episodes >= 20
    assert reproduce.PROTOCOLS["cpu"].minutes == 60.0 and len(reproduce.PROTOCOLS["cpu"].seeds) >= 5


def test_reproduce_paper_reports_every_finished_part_whichever_run_made_it(tmp_path, monkeypatch, capsys):
    """A run of one task or agent must not drop the others' rows from the CSVs (it used to write only
    its own), and seeds sort numerically."""
    with pytest.raises(SystemExit, match="no finished parts"):
        reproduce.main(["--preset", "quick", "--out", str(tmp_path), "--report"])
    part = {"format": reproduce.PART_FORMAT, "minutes": [0.5, 1.0], "progress": [0.4, 0.6], "final": [0.5, 0.7],
            "wall_s": 1.0}
    for name in ("PointReach_nominal_seed0", "PointReach_reward-free_seed10", "PointReach_reward-free_seed2",
                 "PointReach_reward-free-anchored_seed0", "OrbitalNavigation-v0_zero-shot_seed1"):
        reproduce.cached(tmp_path / "parts" / f"{name}.json", lambda: part, "cpu")
    results = reproduce.finished_parts(tmp_path)
    assert set(results) == {"OrbitalNavigation-v0", "PointReach"}
    assert list(results["PointReach"]) == ["nominal", "reward-free", "reward-free-anchored"]
    assert list(results["PointReach"]["reward-free"]) == [2, 10]
    reproduce.main(["--preset", "quick", "--tasks", "PointReach", "--out", str(tmp_path), "--report"])
    summary = (tmp_path / "summary.csv").read_text()
    assert "OrbitalNavigation-v0,zero-shot,1" in summary and "PointReach,reward-free,10" in summary
    assert (tmp_path / "progress_OrbitalNavigation-v0.png").exists()
    report = (tmp_path / "report.md").read_text()
    assert "## PointReach" in report and "| zero-shot | 1 |" in report and "--report" in report
    reproduce.cached(tmp_path / "parts" / "PointReach_zero-shot_seed0.json", lambda: {"final": [0.5]}, "cpu")
    with pytest.raises(SystemExit, match="before the periodic evaluations"):
        reproduce.finished_parts(tmp_path)


def test_reproduce_paper_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        reproduce.main(["--help"])
    assert exit_.value.code == 0
    assert "--preset" in capsys.readouterr().out


def test_reproduce_paper_refuses_non_positive_episodes(capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err


def test_the_upper_bound_is_pre_trained_on_the_broken_robot_once_per_task_and_resumes(tmp_path, monkeypatch):
    calls = []

    class Trained:
        num_timesteps = 3000

    def fake_pretrain(protocol, task, steps, envs, seed, **kwargs):
        calls.append((task, steps, seed, kwargs["broken"], kwargs["resume_run"], kwargs["run"].folder))
        return Trained()

    monkeypatch.setattr(reproduce, "pretrain", fake_pretrain)
    monkeypatch.setattr(reproduce, "evaluation_env", lambda *args, **kwargs: None)
    monkeypatch.setattr(reproduce, "evaluate_progress", lambda model, env, episodes: np.full(episodes, 0.9))
    monkeypatch.setattr(reproduce, "nominal_scores", lambda *args: {"format": reproduce.PART_FORMAT, "final": [0.8]})
    reproduce.main(["--preset", "quick", "--agents", "upper-bound", "--seeds", "3", "4", "--out", str(tmp_path)])
    protocol = reproduce.PROTOCOLS["quick"]
    assert calls == [("PointReach", protocol.pretrain_steps, 3, True, True, tmp_path / "upper_bound" / "PointReach")]
    part = tmp_path / "parts" / "PointReach_upper-bound_seed3.json"
    assert part.exists() and not (tmp_path / "parts" / "PointReach_upper-bound_seed4.json").exists()
