"""examples/benchmark_adaptation.py: one short run on the toy task reports consistent figures (no timing)."""

from __future__ import annotations

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
import benchmark_adaptation  # noqa: E402


def test_real_time_ratio_follows_from_the_update_rate():
    (row,) = benchmark_adaptation.main(["--task", "PointReach", "--preset", "quick", "--updates", "2", "--device", "cpu"])
    assert row["updates"] >= 2 and row["hz"] == pytest.approx(10.0)
    per_step = 512.0 / (8 * 32)  # the quick protocol's ratio over its batch
    assert row["needed"] == pytest.approx(per_step * 10.0)
    assert row["real_time"] == pytest.approx(row["updates_per_s"] / row["needed"])


def test_bad_update_count_is_refused(capsys):
    with pytest.raises(SystemExit):
        benchmark_adaptation.main(["--updates", "0"])
    assert "--updates must be positive" in capsys.readouterr().err
