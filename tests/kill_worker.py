"""Launcher for the kill test: imports torch once, then forks one training process per line read.

    python -m tests.kill_worker RUN_DIR EVERY

For each ``go <total>`` line on stdin it forks a child that resumes from the newest complete
checkpoint in ``RUN_DIR`` (or starts fresh), trains toward ``total`` steps with a checkpoint
(model and replay) every ``EVERY`` steps and prints ``pid``, ``started <step>`` and ``done <step>``; the
launcher prints ``exit <status>`` once the child is gone. The test SIGKILLs children at random.
"""

from __future__ import annotations

import os
import sys
import traceback

import torch

from sb3_dreamer import DreamerV3
from sb3_dreamer.checkpoint import CheckpointEvery, RunFolder
from tests.conftest import TEST_KWARGS
from tests.toy_envs import PointReach

#: The tests' model at a sixteenth of an update per step, so a busy CI machine still makes steps.
KWARGS = {**TEST_KWARGS, "train_ratio": 16.0}


def say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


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
