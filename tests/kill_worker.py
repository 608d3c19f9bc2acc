"""Launcher for the kill test: imports torch once, then forks one training process per line read.

    python -m tests.kill_worker RUN_DIR EVERY

For each ``go <total>`` line on stdin it forks a child that resumes from the newest complete
checkpoint in ``RUN_DIR`` (or starts fresh), trains toward ``total`` steps with a checkpoint
(model and replay) every ``EVERY`` steps and prints ``pid``, ``started <step>`` and ``done <step>``; the
launcher prints ``exit <status>`` once the child is gone. The test SIGKILLs children at random
and in the middle of replay writes, which the worker spreads over 0.2 s to give it the chance.
"""

from __future__ import annotations

import io
import os
import sys
import time
import traceback

import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import CheckpointEvery, RunFolder
from sb3_dreamer.dreamer import REPLAY_FORMAT
from tests.conftest import TEST_KWARGS

#: The tests' model at a sixteenth of an update per step, so a busy CI machine still makes steps.
KWARGS = {**TEST_KWARGS, "train_ratio": 16.0}


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def slow_replay_writes() -> None:
    """Write each replay file in two halves 0.2 s apart, so that a kill can land inside the write."""
    real_save = torch.save

    def save(obj, file, *args, **kwargs):
        if not (isinstance(obj, dict) and obj.get("format") == REPLAY_FORMAT):
            return real_save(obj, file, *args, **kwargs)
        buffer = io.BytesIO()
        real_save(obj, buffer, *args, **kwargs)
        data = buffer.getvalue()
        file.write(data[: len(data) // 2])
        file.flush()
        time.sleep(0.2)
        file.write(data[len(data) // 2:])
        return None

    torch.save = save


def train(run: RunFolder, total: int, every: int) -> None:
    """Resume from the newest complete checkpoint (or start) and train to ``total`` steps."""
    latest = run.latest()
    model = (DreamerV3("MlpPolicy", PointReach(), seed=0, **KWARGS) if latest is None
             else latest.load(PointReach()))
    say(f"started {model.num_timesteps}")
    model.learn(total - model.num_timesteps, callback=CheckpointEvery(run, every, replay=True),
                reset_num_timesteps=False)
    say(f"done {model.num_timesteps}")


def main() -> None:
    torch.set_num_threads(1)
    slow_replay_writes()
    DreamerV3("MlpPolicy", PointReach(), **KWARGS).learn(1)  # pay torch's first-use costs before forking
    run, every = RunFolder(sys.argv[1]), int(sys.argv[2])
    for line in sys.stdin:
        command, *total = line.split()
        if command != "go":
            break
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                train(run, int(total[0]), every)
            except BaseException:
                traceback.print_exc()
                code = 1
            finally:
                sys.stdout.flush()
                os._exit(code)
        say(f"pid {pid}")
        _, status = os.waitpid(pid, 0)
        say(f"exit {os.waitstatus_to_exitcode(status)}")


if __name__ == "__main__":
    main()
