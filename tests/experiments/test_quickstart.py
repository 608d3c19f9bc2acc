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


def test_the_adaptation_figure_is_written(tmp_path):
    from types import SimpleNamespace

    import numpy as np

    from experiments.curves import plot_adaptation

    episodes = [SimpleNamespace(minutes=0.1 * i, score=0.5 + 0.01 * i) for i in range(12)]
    plot_adaptation(tmp_path / "fig.png", episodes, {"nominal": np.array([0.7])}, 2.0, title="toy")
    assert (tmp_path / "fig.png").stat().st_size > 1000
