"""experiments/pixel_reach.py writes its curve and figure, with the reference levels."""

from __future__ import annotations

from experiments import pixel_reach
from experiments.curves import read_curve


def test_pixel_reach_writes_its_curve_and_figure(tmp_path, capsys):
    pixel_reach.main(["--steps", "40", "--every", "20", "--out", str(tmp_path)])
    curve = read_curve(tmp_path / "curve.csv")
    assert list(curve["env_steps"]) == [0, 20, 40]
    assert ((0 < curve["eval_progress"]) & (curve["eval_progress"] <= 1)).all()
    assert (tmp_path / "curve.png").stat().st_size > 0
    assert "random actions" in capsys.readouterr().out
