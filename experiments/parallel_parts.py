"""Run the comparison's windows in parallel: ``--workers`` processes at a time, each one unfinished
(task, agent, seed) part of ``reproduce_paper``, seed by seed so that the seeds finished first are
complete across tasks and agents. A killed run starts again where it stopped: finished parts are
skipped, as ``reproduce_paper`` itself does.

    python -m experiments.parallel_parts --workers 2 --out docs/results/paper_comparison_cpu60 \\
        --tasks OrbitalNavigation-v0 --agents privileged reward-free --seeds 3 4

On one GPU, start CUDA MPS first (``nvidia-cuda-mps-control -d``) so that the workers' small kernels
run side by side: twelve windows at once on an H100 took 7-13 minutes each
(``docs/results/paper_comparison.md``). Each part's output goes to ``<logs>/<part>.log``.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

from experiments.cli import non_negative_int, positive_int
from experiments.protocol import PROTOCOLS
from experiments.reproduce_paper import AGENTS
from experiments.tasks import DEGRADATIONS


class Part(NamedTuple):
    """One (task, agent, seed) window of the comparison."""

    task: str
    agent: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.task}_{self.agent}_seed{self.seed}"


def pending(out: pathlib.Path, tasks: list[str], agents: list[str], seeds: list[int]) -> list[Part]:
    """The parts without a finished file in ``out/parts``, seed by seed, then task, then agent."""
    parts = [Part(task, agent, seed) for seed in seeds for task in tasks for agent in agents]
    return [part for part in parts if not (out / "parts" / f"{part.name}.json").exists()]


def command(part: Part, preset: str, out: pathlib.Path, device: str) -> list[str]:
    """The ``reproduce_paper`` command that makes ``part``."""
    return [sys.executable, "-m", "experiments.reproduce_paper", "--preset", preset, "--device", device,
            "--out", str(out), "--tasks", part.task, "--seeds", str(part.seed), "--agents", part.agent]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=positive_int, required=True, help="parts run at the same time")
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="cpu")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="the comparison's folder (parts/ in it)")
    parser.add_argument("--tasks", nargs="+", choices=sorted(DEGRADATIONS), required=True)
    parser.add_argument("--agents", nargs="+", choices=AGENTS, required=True)
    parser.add_argument("--seeds", nargs="+", type=non_negative_int, required=True)
    parser.add_argument("--device", default="auto", help="torch device of the agents: auto, cpu, cuda")
    parser.add_argument("--logs", type=pathlib.Path, help="folder of each part's output (default: <out>/logs)")
    args = parser.parse_args(argv)

    parts = pending(args.out, args.tasks, args.agents, args.seeds)
    logs = args.logs or args.out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    print(f"{len(parts)} part(s) to run, {args.workers} at a time; output in {logs}", flush=True)

    def run(part: Part) -> None:
        start = time.perf_counter()
        with open(logs / f"{part.name}.log", "w") as log:
            code = subprocess.call(command(part, args.preset, args.out, args.device), stdout=log,
                                   stderr=subprocess.STDOUT)
        state = "done" if code == 0 else f"FAILED (exit {code}, see its log)"
        print(f"{part.name}: {state} in {time.perf_counter() - start:.0f} s", flush=True)

    with ThreadPoolExecutor(args.workers) as pool:
        list(pool.map(run, parts))


if __name__ == "__main__":
    main()
