"""experiments/env_benchmark.py runs and reports both paths for every world count."""

from __future__ import annotations

import math

from experiments import env_benchmark


def test_env_benchmark_reports_each_world_count(capsys):
    rows = env_benchmark.main(["--env", "OrbitalNavigation-v0", "--device", "cpu", "--worlds", "1", "3",
                        "--seconds", "0.05", "--numpy-max-worlds", "1"])
    assert [row["worlds"] for row in rows] == [1, 3]
    assert all(row["step_torch"] > 0 for row in rows)
    assert rows[0]["step_numpy"] > 0 and math.isnan(rows[1]["step_numpy"])  # numpy path skipped above 1 world
    printed = capsys.readouterr().out
    assert "OrbitalNavigation-v0 on CPU" in printed and "step_torch env-steps/s" in printed


def test_env_benchmark_times_the_camera_observation(capsys):
    rows = env_benchmark.main(["--env", "OrbitalNavigation-v0", "--device", "cpu", "--worlds", "2",
                               "--seconds", "0.05", "--camera", "16", "12"])
    assert rows[0]["step_torch"] > 0 and rows[0]["step_numpy"] > 0
    assert "camera 16x12" in capsys.readouterr().out
