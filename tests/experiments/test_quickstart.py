"""``experiments.quickstart``: the quickstart on any task of the examples (the toy, pre-training first),
its options and refusals (``examples/quickstart.py``, the user-facing one: ``tests/examples/``)."""

from __future__ import annotations

import pytest

from experiments import quickstart


def test_quickstart_on_any_task_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        quickstart.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--task" in out and "--preset" in out and "--from-scratch" in out


def test_quickstart_on_any_task_refuses_non_positive_episodes_and_a_missing_agent(tmp_path, capsys):
    with pytest.raises(SystemExit):
        quickstart.main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        quickstart.main(["--task", "PointReach", "--checkpoint", str(tmp_path / "none.zip")])
    assert "no pre-trained agent at" in capsys.readouterr().err
    assert quickstart.QUICK_MINUTES == {"quick": 1.0, "cpu": 3.0, "paper": 60.0}
