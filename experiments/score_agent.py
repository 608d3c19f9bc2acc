"""Score a DreamerV3 agent against the failure checks: nominal, zero-shot on the broken robot, and
the scripted and failure-aware references on the same worlds.

    python -m experiments.score_agent examples/checkpoints/OrbitalNavigation-v0.zip --task OrbitalNavigation-v0
    python -m experiments.score_agent run/step_000000432000/model.zip --task PlanetaryTraversal-v0 \\
        --option speed_tolerance=0.01

The agent plays one episode per world, deterministically, on ``--worlds`` randomised worlds of
``--seed`` in the examples' envs (``experiments/tasks.TASK_OPTIONS``; ``--option`` gives the options the
agent was trained with), the worlds ``experiments/task_baselines.py`` scores its references on. It
prints each score with its standard deviation over worlds and the ratios the failure checks read:
zero-shot over nominal (the failure hurts: at most 60%), nominal over scripted (the agent is good:
at least 85%) and failure-aware over nominal (the failure can be recovered: at least 80%).
"""

from __future__ import annotations

import argparse
import math
import pathlib
from typing import Any

import numpy as np

from experiments.cli import non_negative_int, positive_int, task_option
from experiments.task_baselines import TASKS, reference_scores
from experiments.tasks import make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.evaluation import evaluate_progress


def agent_scores(checkpoint: pathlib.Path, task: str, worlds: int, seed: int,
                 options: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Each world's episode progress of the agent on the nominal and on the broken robot."""
    scores = {}
    for robot, broken in (("nominal", False), ("broken", True)):
        env = make_env(task, broken=broken, num_envs=worlds, seed=seed, device="cpu", **(options or {}))
        model = DreamerV3.load(checkpoint, env=env, device="cpu", compile=False)
        scores[robot] = np.asarray(evaluate_progress(model, env, n_episodes=worlds, deterministic=True))
        env.close()
    return scores


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=pathlib.Path, help="a saved DreamerV3 agent (.zip)")
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="a task option the agent was trained with (repeatable)")
    args = parser.parse_args(argv)
    if not args.checkpoint.is_file():
        parser.error(f"no saved agent at {args.checkpoint}")
    options = dict(args.option)
    agent = agent_scores(args.checkpoint, args.task, args.worlds, args.seed, options)
    references = reference_scores(args.task, args.worlds, args.seed, names=("scripted", "aware"), options=options)
    nominal, broken = float(agent["nominal"].mean()), float(agent["broken"].mean())
    print(f"{args.task}, {args.checkpoint}: {args.worlds} randomised worlds of seed {args.seed}, one episode each")
    print(f"  agent, nominal robot    {nominal:.3f} +- {agent['nominal'].std():.3f}")
    print(f"  agent, broken robot     {broken:.3f} +- {agent['broken'].std():.3f}")
    print(f"  scripted, nominal       {references['scripted']:.3f}")
    aware = references["aware"]
    print(f"  failure-aware, broken   {aware:.3f}")
    ratios = {"zero-shot / nominal": broken / nominal if nominal else math.nan,
              "nominal / scripted": nominal / references["scripted"] if references["scripted"] else math.nan,
              "failure-aware / nominal": aware / nominal if nominal else math.nan}
    print("  " + ", ".join(f"{name} {value:.0%}" for name, value in ratios.items() if not math.isnan(value)))
    return {"nominal": nominal, "broken": broken, **references, **ratios}


if __name__ == "__main__":
    main()
