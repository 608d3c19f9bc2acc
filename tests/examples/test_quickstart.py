"""``examples/quickstart.py``: its adaptation settings (the ``cpu`` protocol's and the comparison's
agents, written out in the script: they must not drift from ``experiments``), its options, and a
short run of both agents that writes the table and the figure."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys

import pytest

from experiments.protocol import CPU
from experiments.reproduce_paper import ADAPTING
from tests.example_scripts import EXAMPLES, load_example

quickstart = load_example("quickstart")


def _freeze_of(method: str) -> str:
    """The literal ``freeze`` of the quickstart's one ``model.<method>(...)`` call."""
    calls = [node for node in ast.walk(ast.parse(inspect.getsource(quickstart)))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == method]
    assert len(calls) == 1, f"the quickstart makes one {method} call"
    return next(ast.literal_eval(k.value) for k in calls[0].keywords if k.arg == "freeze")


def test_quickstart_adapts_as_the_comparisons_agents_with_the_cpu_protocols_settings():
    assert quickstart.TRAIN_RATIO == CPU.train_ratio and quickstart.ACTION_NOISE == CPU.action_noise
    assert quickstart.LEARNING_RATE == CPU.world_model_lr == CPU.actor_critic_lr
    assert _freeze_of("reward_free_adapt") == ADAPTING["reward-free"][1] == "dynamics", "the paper's freeze"
    assert _freeze_of("adapt") == ADAPTING["privileged"][1]
    # The window ends at the comparison's first evaluation, where it measured the reward-free gain.
    assert quickstart.QUICK_MINUTES == CPU.minutes / CPU.eval_points and quickstart.CHECKPOINT.exists()


def test_quickstart_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        quickstart.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--minutes" in out and "--no-privileged" in out


def test_quickstart_refuses_non_positive_episodes_and_a_missing_agent(tmp_path, capsys):
    with pytest.raises(SystemExit):
        quickstart.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        quickstart.main(["--checkpoint", str(tmp_path / "none.zip")])
    assert "no pre-trained agent at" in capsys.readouterr().err


def test_quickstart_runs_both_agents_and_writes_the_table_and_the_figure(tmp_path):
    figure = tmp_path / "quickstart.png"
    run = subprocess.run([sys.executable, str(EXAMPLES / "quickstart.py"), "--minutes", "0.05", "--episodes", "2",
                          "--plot", str(figure)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    for row in ("pre-trained, nominal robot", "zero-shot, broken robot", "reward-free, the paper's freeze, 0.05 min",
                "privileged (rewards, all trainable), 0.05 min"):
        assert row in run.stdout, run.stdout[-2000:]
    assert figure.stat().st_size > 1000
