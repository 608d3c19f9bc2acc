"""``--baseline`` of experiments/benchmark_peer.py and ``--learn`` of experiments/benchmark.py: the
worker process on another checkout (this one, as its own baseline), the refusals of a directory
that is not one, and short eager runs on CPU."""

from __future__ import annotations

import os
import pathlib

import pytest
import torch

from experiments import benchmark, benchmark_peer
from experiments.benchmark import Worker

ROOT = pathlib.Path(__file__).resolve().parents[2]

#: ``build_ours`` arguments of a debug model that updates in milliseconds.
TINY = dict(imag_last=0, batch_size=4, batch_length=8, no_cuda_graph=False, compile=False, device="cpu",
            obs_dim=5, action_dim=2)


@pytest.fixture
def matmul_precision():
    """benchmark_peer.main sets the float32 matmul precision process-wide; put it back."""
    saved = torch.get_float32_matmul_precision()
    yield
    torch.set_float32_matmul_precision(saved)


def test_the_baseline_worker_times_as_many_updates_as_asked():
    with Worker(ROOT, benchmark_peer.BASELINE_TASK, dict(size="debug", threads=1, args=TINY)) as worker:
        assert pathlib.Path(worker.sb3_dreamer) == ROOT / "sb3_dreamer"
        times = worker(2)
        assert len(times) == 2 and all(t > 0 for t in times)
        assert worker(0) == []


def test_what_the_library_prints_is_never_taken_for_an_answer():
    task = ("print('noise from set-up')\nos.write(1, b'raw noise on fd 1')\n"
            "def serve(count):\n    print('noise from serve')\n    return list(range(count))\n")
    with Worker(ROOT, task, {}) as worker:
        assert worker(3) == [0, 1, 2]


def test_a_worker_that_imports_another_checkout_stops_naming_both(tmp_path, monkeypatch, capfd):
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # this checkout's sb3_dreamer, not one under tmp_path
    with pytest.raises(RuntimeError, match="exited with code 1"):
        Worker(tmp_path, "", {})
    assert f"sb3_dreamer was imported from {ROOT / 'sb3_dreamer' / '__init__.py'}, not from {tmp_path}" in \
        capfd.readouterr().err


def test_ours_beside_this_checkout_as_baseline(matmul_precision, tmp_path, capsys):
    result = benchmark_peer.main(["--baseline", str(ROOT), "--size", "debug", "--device", "cpu", "--threads", "1",
                                  "--batch-size", "4", "--batch-length", "8", "--obs-dim", "5", "--action-dim", "2",
                                  "--warmup", "1", "--rounds", "2", "--updates", "1", "--json", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert "ours: 1 warm-up updates in" in out and "baseline (" in out and "round 2: ours" in out
    assert set(result["warmup_s"]) == {"ours", "baseline"} and "peer_ms" not in result
    assert result["baseline"] == str(ROOT) and result["ours_ms"] > 0 and result["baseline_ms"] > 0
    assert result["ratio_baseline_min"] <= result["ratio_baseline_over_ours"] <= result["ratio_baseline_max"]
    assert (tmp_path / "r").read_text().count("\n") == 1


def _fake_checkout(root: pathlib.Path, files: tuple[str, ...]) -> pathlib.Path:
    for name in files:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("")
    return root


def _parse_learn(argv: list[str]):
    return benchmark.parse_learn_args(["--learn", *argv])


@pytest.mark.parametrize("parse", [benchmark_peer.parse_args, _parse_learn])
def test_a_baseline_that_is_not_a_checkout_fails_clearly(tmp_path, parse, capsys):
    with pytest.raises(SystemExit):
        parse(["--baseline", str(tmp_path / "absent")])
    assert "no such directory (expected a checkout of this repository" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse(["--baseline", str(tmp_path)])
    assert "is not a checkout of this repository: missing sb3_dreamer/__init__.py" in capsys.readouterr().err


def test_the_update_baseline_needs_its_benchmark_peer(tmp_path, capsys):
    _fake_checkout(tmp_path, ("sb3_dreamer/__init__.py",))
    with pytest.raises(SystemExit):
        benchmark_peer.parse_args(["--baseline", str(tmp_path)])
    assert "missing experiments/benchmark_peer.py" in capsys.readouterr().err
    args = benchmark_peer.parse_args(["--baseline", str(_fake_checkout(tmp_path, benchmark_peer.BASELINE_FILES)),
                                      "--size", "debug"])
    assert args.baseline == tmp_path.resolve() and args.peer is None


@pytest.mark.parametrize(("argv", "message"), [
    ([], "give --peer PATH, --baseline DIR or both"),
    (["--baseline", str(ROOT), "--cold-compile"], "--cold-compile times cold compiles: it needs --compile"),
    (["--peer", str(ROOT), "--size", "debug"], "--size debug has no r2dreamer counterpart"),
])
def test_runs_that_cannot_be_timed_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit):
        benchmark_peer.parse_args(argv)
    assert message in capsys.readouterr().err


def test_a_compile_cache_is_used_inside_and_the_old_one_restored(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", "/before")
    monkeypatch.delenv("TRITON_CACHE_DIR", raising=False)
    with benchmark_peer.compile_cache(str(tmp_path)):
        assert os.environ["TORCHINDUCTOR_CACHE_DIR"] == str(tmp_path)
        assert os.environ["TRITON_CACHE_DIR"] == str(tmp_path / "triton")
    assert os.environ["TORCHINDUCTOR_CACHE_DIR"] == "/before" and "TRITON_CACHE_DIR" not in os.environ
    with benchmark_peer.compile_cache(None):
        assert os.environ["TORCHINDUCTOR_CACHE_DIR"] == "/before"


def test_learn_throughput_beside_this_checkout_as_baseline(capsys):
    args = benchmark.parse_learn_args(["--learn", "--baseline", str(ROOT), "--size", "debug", "--no-compile",
                                       "--threads", "1", "--warmup-steps", "40", "--steps", "8", "--rounds", "1"])
    result = benchmark.learn_benchmark(args)
    out = capsys.readouterr().out
    assert "ours (" in out and "warm-up learn of 40 steps, 4 updates, in" in out and "round 1: " in out
    assert (result["env"], result["size"], result["batch_size"], result["batch_length"]) == ("Pendulum-v1", "debug",
                                                                                              8, 32)
    assert result["train_ratio"] == 128.0 and result["compile"] is False and result["baseline"] == str(ROOT)
    assert result["ours_updates_per_s"] > 0 and result["baseline_updates_per_s"] > 0
    assert result["ratio_min"] <= result["ratio_ours_over_baseline"] <= result["ratio_max"]


def test_learn_is_dispatched_to_its_own_options(tmp_path, capsys):
    with pytest.raises(SystemExit):
        benchmark.main(["--learn", "--baseline", str(tmp_path / "absent")])
    assert "--baseline" in capsys.readouterr().err


def test_the_revision_is_the_checkouts_own_and_never_its_parents():
    """A ``git archive`` of an old commit unpacked inside this checkout is not this checkout's HEAD."""
    head = benchmark.revision(ROOT)
    assert head and len(head) >= 7
    assert benchmark.revision(ROOT / "sb3_dreamer") is None
