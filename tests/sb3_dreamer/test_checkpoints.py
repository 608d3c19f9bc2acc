"""Checkpoints that survive SIGKILL: training processes killed at random moments (some while
saving) always leave a newest complete checkpoint that loads, and training resumes from it."""

from __future__ import annotations

import json
import os
import pathlib
import random
import select
import signal
import subprocess
import sys
import time
import zipfile

import pytest
import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import MANIFEST, MODEL, REPLAY, CheckpointEvery, RunFolder
from sb3_dreamer.dreamer import REPLAY_FORMAT
from sb3_dreamer.files import is_partial
from tests.conftest import TEST_KWARGS

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


class Lines:
    """Lines of a child's stdout, read with a timeout (a hung or crashed child fails the test)."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.process = process
        self.buffer = b""

    def expect(self, prefix: str, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while b"\n" not in self.buffer:
            ready, _, _ = select.select([self.process.stdout], [], [], max(deadline - time.monotonic(), 0))
            chunk = os.read(self.process.stdout.fileno(), 4096) if ready else b""
            if not chunk:
                raise AssertionError(f"no {prefix!r} line from the worker; its stderr:\n{self._stderr()}")
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b"\n", 1)
        text = line.decode()
        assert text.startswith(prefix), f"expected {prefix!r}, got {text!r}; stderr:\n{self._stderr()}"
        return text[len(prefix):].strip()

    def _stderr(self) -> str:
        self.process.kill()
        return self.process.communicate()[1].decode()[-3000:]


def _unfinished(run: pathlib.Path) -> set[pathlib.Path]:
    """Partial files and checkpoint folders without a manifest: the traces of an interrupted save."""
    traces = {p for p in run.glob("step_*/*") if is_partial(p)}
    return traces | {f for f in run.glob("step_*") if not (f / MANIFEST).exists()}


def _partial_replays(run: pathlib.Path) -> set[pathlib.Path]:
    """Replay files being written (or left half-written by a kill)."""
    return {p for p in run.glob(f"step_*/.{REPLAY}*") if is_partial(p)}


def _check_every_file(run: pathlib.Path) -> int:
    """Every named file in the run folder is whole and belongs to its step; the newest complete
    checkpoint loads with consistent counters. Returns its step (0 when there is none)."""
    for folder in run.glob("step_*"):
        step = int(folder.name.split("_")[1])
        if (folder / MODEL).exists():
            with zipfile.ZipFile(folder / MODEL) as archive:
                assert archive.testzip() is None, folder
                assert json.loads(archive.read("data"))["num_timesteps"] == step
        if (folder / REPLAY).exists():
            state = torch.load(folder / REPLAY, weights_only=True)
            assert state["format"] == REPLAY_FORMAT and state["counters"]["num_timesteps"] == step
    checkpoints = RunFolder(run).checkpoints()
    for checkpoint in checkpoints:
        checkpoint.verify()
    if not checkpoints:
        return 0
    model = checkpoints[-1].load(PointReach())
    assert len(model.replay_buffer) > 0
    return model.num_timesteps


KILLS = 15


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the worker forks its training processes")
def test_sigkilled_training_resumes_from_the_newest_complete_checkpoint(tmp_path):
    run = tmp_path / "run"
    worker = subprocess.Popen([sys.executable, "-m", "tests.kill_worker", str(run), "10"], cwd=ROOT, env=ENV,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines, rng = Lines(worker), random.Random(0)
    newest, during_save, during_replay, progressed = 0, 0, 0, 0

    def start(total: int) -> int:
        worker.stdin.write(f"go {total}\n".encode())
        worker.stdin.flush()
        pid = int(lines.expect("pid"))
        assert int(lines.expect("started")) == newest  # resumed from the newest complete checkpoint
        return pid

    try:
        for kill in range(KILLS):
            before, replays_before = _unfinished(run), _partial_replays(run)
            pid = start(10**9)
            if kill % 3:  # kill as soon as a new save (1) or a new replay write (2) is under way
                traces = _unfinished if kill % 3 == 1 else _partial_replays
                old = before if kill % 3 == 1 else replays_before
                deadline = time.monotonic() + 30.0
                while not traces(run) - old and time.monotonic() < deadline:
                    time.sleep(0.001)
            else:
                time.sleep(rng.uniform(0.3, 1.5))
            os.kill(pid, signal.SIGKILL)
            assert int(lines.expect("exit")) == -signal.SIGKILL
            during_save += bool(_unfinished(run) - before)
            during_replay += bool(_partial_replays(run) - replays_before)
            step = _check_every_file(run)
            progressed += step > newest
            newest = step
        start(newest + 40)
        assert int(lines.expect("done")) == newest + 40
        assert int(lines.expect("exit")) == 0
    finally:
        worker.kill()
        worker.communicate()
    print(f"{KILLS} kills, {during_save} during a save ({during_replay} inside a replay write), {progressed} after "
          f"a new checkpoint; finished at {newest + 40}")
    assert during_save >= KILLS // 4, f"only {during_save} of {KILLS} kills interrupted a save"
    assert during_replay >= 5, f"only {during_replay} of {KILLS} kills landed inside a replay write"
    assert progressed >= 2, f"training advanced past a checkpoint in only {progressed} of {KILLS} runs"
    assert RunFolder(run).latest().num_timesteps == newest + 40


def test_checkpoint_callback_saves_every_interval_and_keeps_the_newest(tmp_path):
    folder = RunFolder(tmp_path / "run", keep=2)
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(90, callback=CheckpointEvery(folder, 40, metadata={"task": "PointReach"}))
    assert [c.num_timesteps for c in folder.checkpoints()] == [80, 90]  # 40 pruned; 90 at the end
    latest = folder.latest()
    assert latest.metadata == {"task": "PointReach"} and not latest.has_replay
    (latest.folder / MODEL).write_bytes(b"x" * (latest.folder / MODEL).stat().st_size)
    with pytest.raises(ValueError, match=r"model\.zip' differs from what"):
        latest.load(PointReach())


@pytest.mark.parametrize("damaged", [MODEL, REPLAY])
def test_a_damaged_newest_checkpoint_is_skipped_by_name_for_the_older_intact_one(tmp_path, damaged):
    """A same-size corruption (the size check alone passes it) of the newest model or replay: resume
    takes the older checkpoint, with a warning naming the skipped one and its file."""
    folder = RunFolder(tmp_path / "run")
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(90, callback=CheckpointEvery(folder, 40, replay=True))
    newest = folder.latest()
    assert newest.num_timesteps == 90
    path = newest.folder / damaged
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.warns(UserWarning, match=rf"skipping checkpoint .*step_000000000090: checkpoint file .*{damaged}"):
        latest = folder.latest()
    assert latest.num_timesteps == 80
    assert latest.load(PointReach()).num_timesteps == 80


def _lock_held_by(folder: RunFolder, pid: int, host: str) -> None:
    folder.folder.mkdir(parents=True, exist_ok=True)
    (folder.folder / "LOCK").write_text(json.dumps({"pid": pid, "host": host, "started": "2026-12-21 10:00:00 UTC"}))


def test_a_second_writer_is_refused_by_name_and_a_stale_lock_is_taken_over(tmp_path):
    import socket

    from sb3_dreamer.checkpoint import RunFolderLocked

    folder = RunFolder(tmp_path / "run")
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _lock_held_by(folder, other.pid, socket.gethostname())
        model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
        with pytest.raises(RunFolderLocked, match=rf"being written by process {other.pid} on host .*started "
                                                  r"2026-12-21 10:00:00 UTC"):
            model.learn(50, callback=CheckpointEvery(folder, 40))
        assert folder.checkpoints() == []  # refused before writing anything
    finally:
        other.kill()
        other.wait()
    with pytest.warns(UserWarning, match=rf"removing the stale lock .*process {other.pid} .* is gone"):
        model.learn(50, callback=CheckpointEvery(folder, 40))
    assert [c.num_timesteps for c in folder.checkpoints()] == [40, 50]
    assert not (folder.folder / "LOCK").exists()  # released when training ended
    _lock_held_by(folder, 1, "another-host")  # another host's process cannot be checked: never stale
    with pytest.raises(RunFolderLocked, match="process 1 on host another-host"):
        folder.acquire()


def test_the_lock_is_reentrant_within_its_process(tmp_path):
    folder = RunFolder(tmp_path / "run")
    folder.acquire()
    folder.acquire()
    folder.release()
    assert not (folder.folder / "LOCK").exists()
