"""``examples/quickstart.py``: its options, its adaptation settings (the ``cpu`` protocol's, written
out in the script: they must not drift from ``experiments.protocol.CPU``), and a short run."""

from __future__ import annotations

import ast
import inspect

import pytest

from experiments.protocol import CPU
from sb3_dreamer import DreamerV3
from tests.example_scripts import load_example

quickstart = load_example("quickstart")


def _reward_free_adapt_keywords() -> dict[str, object]:
    """The literal keyword arguments of the quickstart's one ``reward_free_adapt(...)`` call."""
    calls = [node for node in ast.walk(ast.parse(inspect.getsource(quickstart)))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
             and node.func.attr == "reward_free_adapt"]
    assert len(calls) == 1, "the quickstart makes one reward_free_adapt call"
    literals = {}
    for keyword in calls[0].keywords:
        try:
            literals[keyword.arg] = ast.literal_eval(keyword.value)
        except ValueError:
            pass  # the env, minutes and callback are names
    return literals


def test_quickstart_adapts_with_the_cpu_protocols_settings():
    keywords = _reward_free_adapt_keywords()
    settings = {"train_ratio": CPU.train_ratio, "freeze": CPU.freeze, "world_model_lr": CPU.world_model_lr,
                "actor_critic_lr": CPU.actor_critic_lr, "action_noise": CPU.action_noise}
    assert {name: keywords.get(name) for name in settings} == settings
    assert keywords["progress_bar"] is True
    # No policy anchor, as experiments.adaptation.adapt (the protocol's reward-free agent): the default.
    assert "policy_anchor" not in keywords
    assert inspect.signature(DreamerV3.reward_free_adapt).parameters["policy_anchor"].default == 0.0
    assert quickstart.QUICK_MINUTES == 3.0 and quickstart.CHECKPOINT.exists()


def test_quickstart_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        quickstart.main(["--help"])
    assert exit_.value.code == 0
    assert "--minutes" in capsys.readouterr().out


def test_quickstart_refuses_non_positive_episodes_and_a_missing_agent(tmp_path, capsys):
    with pytest.raises(SystemExit):
        quickstart.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        quickstart.main(["--checkpoint", str(tmp_path / "none.zip")])
    assert "no pre-trained agent at" in capsys.readouterr().err
