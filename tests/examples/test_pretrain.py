"""``examples/pretrain.py``: its options, bad arguments refused before anything is written, and a run
killed with SIGKILL that ``--resume`` continues (``sb3_dreamer.checkpoint`` itself is tested in
``tests/sb3_dreamer/test_checkpoints.py``)."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from experiments.curves import read_curve
from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import RunFolder
from tests.example_scripts import load_example

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
pretrain = load_example("pretrain")


def test_pretrain_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        pretrain.main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--preset" in out and "--progress-bar" in out and "--resume" in out


@pytest.mark.parametrize("argv", [["--steps", "-5"], ["--steps", "0"], ["--envs", "0"], ["--eval-every", "-1"],
                                  ["--eval-worlds", "0"], ["--seed", "-3"], ["--option", "target_step"]])
def test_pretrain_refuses_bad_arguments_before_it_writes(argv, tmp_path, capsys):
    out = tmp_path / "model.zip"
    out.write_bytes(b"a trained model")
    with pytest.raises(SystemExit) as exit_:
        pretrain.main([*argv, "--out", str(out)])
    assert exit_.value.code == 2 and argv[0] in capsys.readouterr().err
    assert out.read_bytes() == b"a trained model"


def test_pretrain_killed_and_resumed_continues_from_its_last_checkpoint(tmp_path):
    """``examples/pretrain.py`` killed with SIGKILL, then run again with ``--resume``: the model
    and its learning curve continue from the last checkpoint."""
    out, run = tmp_path / "model", tmp_path / "run"
    command = [sys.executable, str(ROOT / "examples" / "pretrain.py"), "--preset", "quick", "--steps", "300",
               "--checkpoint-every", "20", "--checkpoint-replay", "--run-dir", str(run), "--out", str(out),
               "--eval-every", "100", "--eval-worlds", "2"]
    first = subprocess.Popen(command, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 240.0
    while (latest := RunFolder(run).latest()) is None or latest.num_timesteps < 260:  # updates began at 256
        assert first.poll() is None and time.monotonic() < deadline, first.communicate()[1].decode()[-3000:]
        time.sleep(0.05)
    first.send_signal(signal.SIGKILL)
    first.communicate()
    assert not out.with_suffix(".zip").exists()
    newest = RunFolder(run).latest()
    again = subprocess.run([*command, "--resume"], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=240)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"resumed from {newest.folder} at {newest.num_timesteps} steps" in again.stdout
    model = DreamerV3.load(out, env=PointReach())
    assert model.num_timesteps == 300 and model._n_updates > newest.manifest["counters"]["n_updates"]
    assert RunFolder(run).latest().num_timesteps == 300
    curve = read_curve(run / "curve.csv")
    assert list(curve["env_steps"]) == [0, 100, 200, 300]  # rows past the checkpoint were dropped and re-made
    assert np.all(np.diff(curve["wall_s"]) > 0) and np.all(np.isfinite(curve["eval_progress"]))
    assert (tmp_path / "model_curve.png").stat().st_size > 0
