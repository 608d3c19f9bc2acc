"""experiments/benchmark_adaptation.py: one short run on the toy task reports consistent figures (no timing)."""

from __future__ import annotations

import pytest

from experiments import benchmark_adaptation


class FakeClock:
    """A perf_counter whose timed run lasts exactly ``seconds``."""

    def __init__(self, seconds: float) -> None:
        self.readings = iter((100.0, 100.0 + seconds))

    def perf_counter(self) -> float:
        return next(self.readings)


def test_real_time_ratio_is_interaction_seconds_per_wall_second(monkeypatch):
    monkeypatch.setattr(benchmark_adaptation, "time", FakeClock(4.0))
    (row,) = benchmark_adaptation.main(["--task", "PointReach", "--preset", "quick", "--updates", "2",
                                        "--device", "cpu"])
    per_step = 512.0 / (8 * 32)  # updates per env step: the quick protocol's ratio over its batch
    control_dt = 0.1  # PointReach's seconds per env step
    assert row["updates"] >= 2 and row["hz"] == pytest.approx(1.0 / control_dt)
    assert row["updates_per_s"] == pytest.approx(row["updates"] / 4.0)
    interaction_s = row["updates"] / per_step * control_dt  # the env steps those updates needed, in seconds
    assert row["real_time"] == pytest.approx(interaction_s / 4.0)
    assert row["needed"] == pytest.approx(per_step / control_dt)


def test_bad_update_count_is_refused(capsys):
    with pytest.raises(SystemExit):
        benchmark_adaptation.main(["--updates", "0"])
    assert "--updates: must be a positive integer, got 0" in capsys.readouterr().err
