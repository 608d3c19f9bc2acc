"""``experiments.parallel_parts``: the unfinished parts run seed by seed, at most ``--workers`` at a
time, each as its own ``reproduce_paper`` command, and a failed one is reported, not hidden."""

from __future__ import annotations

import threading
import time

import pytest

from experiments import parallel_parts


def test_pending_parts_skip_finished_ones_and_come_seed_by_seed(tmp_path):
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "PointReach_privileged_seed0.json").write_text("{}")
    parts = parallel_parts.pending(tmp_path, ["PointReach", "OrbitalNavigation-v0"], ["privileged", "reward-free"],
                                   [0, 1])
    assert [p.name for p in parts] == [
        "PointReach_reward-free_seed0", "OrbitalNavigation-v0_privileged_seed0",
        "OrbitalNavigation-v0_reward-free_seed0",
        "PointReach_privileged_seed1", "PointReach_reward-free_seed1", "OrbitalNavigation-v0_privileged_seed1",
        "OrbitalNavigation-v0_reward-free_seed1"]
    command = parallel_parts.command(parts[0], "cpu", tmp_path, "cuda")
    assert command[1:] == ["-m", "experiments.reproduce_paper", "--preset", "cpu", "--device", "cuda", "--out",
                           str(tmp_path), "--tasks", "PointReach", "--seeds", "0", "--agents", "reward-free"]


def test_parts_run_at_most_workers_at_a_time_and_failures_are_reported(tmp_path, monkeypatch, capsys):
    running, peak, lock, commands = [0], [0], threading.Lock(), []

    def fake_call(command, stdout, stderr):
        with lock:
            commands.append(command)
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        time.sleep(0.05)
        with lock:
            running[0] -= 1
        return 1 if "3" in command[command.index("--seeds") + 1] else 0

    monkeypatch.setattr(parallel_parts.subprocess, "call", fake_call)
    parallel_parts.main(["--workers", "2", "--out", str(tmp_path), "--tasks", "PointReach", "--agents", "zero-shot",
                         "--seeds", "0", "1", "2", "3", "4"])
    out = capsys.readouterr().out
    assert len(commands) == 5 and peak[0] == 2, "two at a time, every part once"
    assert "PointReach_zero-shot_seed3: FAILED (exit 1, see its log)" in out
    assert "PointReach_zero-shot_seed4: done" in out and (tmp_path / "logs" / "PointReach_zero-shot_seed0.log").exists()


def test_parallel_parts_needs_its_workers(capsys):
    with pytest.raises(SystemExit):
        parallel_parts.main(["--workers", "0", "--out", "x", "--tasks", "PointReach", "--agents", "zero-shot",
                             "--seeds", "0"])
    assert "--workers: must be a positive integer, got 0" in capsys.readouterr().err
