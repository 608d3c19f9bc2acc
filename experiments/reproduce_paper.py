"""Reproduce the paper's comparison: agents x tasks x seeds, progress against interaction time.

    python -m experiments.reproduce_paper --preset quick                                  # PointReach, CPU
    python -m experiments.reproduce_paper --preset cpu --tasks OrbitalNavigation-v0        # shipped agent, CPU
    python -m experiments.reproduce_paper --preset paper --device cuda                     # the three Newton tasks

Agents, as in the paper's Figure 3, all on one broken world with nominal physics:

- ``zero-shot``: the pre-trained policy, unchanged;
- ``privileged``: ``adapt`` with rewards and the whole world model trainable;
- ``reward-free``: ``reward_free_adapt`` with the paper's ``"dynamics"`` freeze (the method);
- ``reward-free-anchored``: the same with our ``"anchored"`` freeze (KL plus reconstruction);
- ``reward-free-policy-anchor``: the paper's ``"dynamics"`` freeze with our policy anchor (a KL
  from the pre-trained actor on imagined states, of the protocol's ``policy_anchor`` weight);
- ``reward-free-anchored-policy-anchor``: both of ours, the ``"anchored"`` freeze and the policy anchor;
- ``from-scratch``: a new agent trained with rewards on the broken robot, with the same
  interaction budget and training ratio as the adapting agents;
- ``upper-bound``: a new agent pre-trained on the broken robot's randomised worlds with the whole
  pre-training budget (the paper's retrained reference; one seed is enough), resumable from its
  run folder ``<out>/upper_bound/<task>``.

Every adapting agent starts from the same pre-trained one. Its progress is measured, not read off
the episodes it plays while exploring: the deterministic policy is scored on
``protocol.eval_episodes`` fresh worlds of the broken robot (nominal physics) before adapting and
at ``protocol.eval_points`` evenly spaced times to the window's end
(:class:`~sb3_dreamer.evaluation.PeriodicEvaluation`); the last is its end-of-window score. The
zero-shot agent does not change, so it is scored once. ``nominal`` is the pre-trained agent on
the nominal robot, the level adaptation tries to get back to.

Each finished (task, agent, seed) is kept in ``<out>/parts/`` so an interrupted run continues
where it stopped. From every finished part there (whichever run made it), writes
``progress.csv`` (task, agent, seed, minutes, progress: the evaluations), ``summary.csv``
(end-of-window scores per seed) and ``progress_<task>.png`` (mean over seeds with its 95%
bootstrap interval as a band), and prints per task: each agent's end-of-window mean with its
interval, its gain over zero-shot (paired by seed; "not separable" where the interval includes
zero), the reward-free recovery (its gain as a fraction of the privileged agent's, undefined where
the privileged gain's interval includes zero), and where each adapting seed peaked and ended.
``--report`` runs nothing and reports the parts already finished.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import platform
import time
from collections.abc import Callable
from functools import partial

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from stable_baselines3.common.utils import get_device

from experiments import intervals
from experiments.adaptation import CHECKPOINTS, adapt, adaptation_env, evaluation_env, load_for_adaptation
from experiments.cli import non_negative_int, positive_int
from experiments.pretraining import policy_for, pretrain
from experiments.protocol import PROTOCOLS, Protocol, select_protocol
from experiments.tasks import DEGRADATIONS
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import steps_for
from sb3_dreamer.checkpoint import RunFolder
from sb3_dreamer.evaluation import EvaluationPoint, PeriodicEvaluation, evaluate_progress
from sb3_dreamer.files import atomic_write

#: Agent -> (adaptation mode, freeze preset, whether the policy anchor is on); zero-shot,
#: from-scratch and upper-bound do not adapt.
ADAPTING = {"privileged": ("privileged", "all", False), "reward-free": ("reward-free", "dynamics", False),
            "reward-free-anchored": ("reward-free", "anchored", False),
            "reward-free-policy-anchor": ("reward-free", "dynamics", True),
            "reward-free-anchored-policy-anchor": ("reward-free", "anchored", True),
            # A control: the world model stays as pre-trained and only the actor-critic retrains in
            # imagination, which separates the dynamics' drift from the retraining on the frozen heads.
            "reward-free-frozen-world-model": ("reward-free", "none", False)}
AGENTS = ("zero-shot", "privileged", "reward-free", "reward-free-anchored", "reward-free-policy-anchor",
          "reward-free-anchored-policy-anchor", "reward-free-frozen-world-model", "from-scratch", "upper-bound")
#: The reward-free agents, whose recovery is reported.
REWARD_FREE = tuple(agent for agent, (mode, _, _) in ADAPTING.items() if mode == "reward-free")
#: Agents scored at the end of pre-training rather than over a window.
LEVELS = ("nominal", "upper-bound")
LABELS = {"zero-shot": "zero-shot", "privileged": "privileged (rewards, all trainable)",
          "reward-free": 'reward-free, "dynamics" (paper)', "reward-free-anchored": 'reward-free, "anchored" (ours)',
          "reward-free-policy-anchor": 'reward-free, "dynamics" + policy anchor (ours)',
          "reward-free-anchored-policy-anchor": 'reward-free, "anchored" + policy anchor (ours)',
          "reward-free-frozen-world-model": 'reward-free, world model frozen (control, "none")',
          "from-scratch": "from scratch, same budget", "upper-bound": "upper bound (pre-trained on the broken robot)",
          "nominal": "pre-trained, nominal robot"}
COLORS = {"zero-shot": "tab:red", "privileged": "tab:blue", "reward-free": "tab:green",
          "reward-free-anchored": "tab:olive", "reward-free-policy-anchor": "tab:purple",
          "reward-free-anchored-policy-anchor": "tab:brown", "reward-free-frozen-world-model": "tab:pink",
          "from-scratch": "tab:gray", "upper-bound": "tab:cyan", "nominal": "black"}
#: Parts written before the evaluations replaced the training episodes' curves have no ``format``.
PART_FORMAT = 2


def periodic_evaluation(protocol: Protocol, task: str, env, seed: int, device: str,
                        episodes: int) -> PeriodicEvaluation:
    """The schedule of deterministic evaluations over one window of ``protocol.minutes`` on ``env``."""
    worlds = evaluation_env(task, True, seed, device, worlds=episodes)
    return PeriodicEvaluation(worlds, steps_for(env, protocol.minutes, None), protocol.eval_points, episodes)


def from_scratch(protocol: Protocol, task: str, env, seed: int, device: str,
                 evaluation: PeriodicEvaluation) -> DreamerV3:
    """A new agent of the protocol's model for ``task`` trained with rewards on ``env`` for the
    window at the adaptation's training ratio: what the adapting agents' budget buys without
    pre-training."""
    settings = {**protocol.model_for(task), "train_ratio": protocol.train_ratio}
    model = DreamerV3(policy_for(env.observation_space), env, seed=seed, device=device, **settings)
    model.learn(steps_for(env, protocol.minutes, None), callback=evaluation)
    return model


def window_result(points: list[EvaluationPoint]) -> dict:
    """A part: the evaluation curve (mean per point) and every episode's score, the last the end
    of the window."""
    return {"format": PART_FORMAT, "minutes": [p.minutes for p in points], "progress": [p.mean for p in points],
            "scores": [list(p.scores) for p in points], "final": list(points[-1].scores)}


def run_agent(protocol: Protocol, task: str, checkpoint: pathlib.Path, seed: int, agent: str,
              device: str, episodes: int) -> dict:
    """One agent's evaluations over the window, for one seed."""
    if agent == "from-scratch":
        env = adaptation_env(task, seed, device)
        evaluation = periodic_evaluation(protocol, task, env, seed, device, episodes)
        from_scratch(protocol, task, env, seed, device, evaluation)
        return window_result(evaluation.points)
    model, env = load_for_adaptation(checkpoint, task, seed, device)
    if agent == "zero-shot":  # unchanged all window: one evaluation stands for every point
        scores = tuple(float(x) for x in evaluate_progress(model, evaluation_env(task, True, seed, device, episodes),
                                                           episodes))
        return window_result([EvaluationPoint(0, 0.0, scores), EvaluationPoint(0, protocol.minutes, scores)])
    mode, freeze, anchored = ADAPTING[agent]
    evaluation = periodic_evaluation(protocol, task, env, seed, device, episodes)
    adapt(model, env, protocol, mode, freeze=freeze, policy_anchor=protocol.policy_anchor if anchored else 0.0,
          callbacks=[evaluation])
    return window_result(evaluation.points)


def nominal_scores(checkpoint: pathlib.Path, task: str, seed: int, device: str, episodes: int) -> dict:
    """The pre-trained agent on the nominal robot: the level adaptation tries to get back to."""
    env = evaluation_env(task, False, seed, device, episodes)
    model = DreamerV3.load(checkpoint, env=env, device=device)
    model.set_random_seed(seed)
    return {"format": PART_FORMAT, "final": evaluate_progress(model, env, episodes).tolist()}


def upper_bound(protocol: Protocol, task: str, seed: int, device: str, episodes: int, out: pathlib.Path) -> dict:
    """An agent pre-trained on the broken robot with the whole pre-training budget and the
    protocol's demonstrations (the scripted controller, which is not told the failure),
    checkpointed in ``out/upper_bound/<task>`` (a killed run resumes there), scored on the broken
    robot."""
    run = RunFolder(out / "upper_bound" / task)
    model = pretrain(protocol, task, protocol.pretrain_steps, protocol.pretrain_envs, seed, broken=True,
                     device=device, run=run, checkpoint_every=max(protocol.pretrain_steps // 40, 1),
                     resume_run=True)
    env = evaluation_env(task, True, seed, device, episodes)
    return {"format": PART_FORMAT, "final": evaluate_progress(model, env, episodes).tolist(),
            "env_steps": int(model.num_timesteps)}


def device_name(device: str) -> str:
    """The processor a part runs on, as its ``device`` field names it: ``cuda (NVIDIA H100 80GB
    HBM3)`` or ``cpu (AMD EPYC)``, so that parts pooled from several machines say where each ran."""
    resolved = get_device(device)
    if resolved.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(resolved)})"
    return f"cpu ({cpu_model()})"


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` where there is one, else the architecture."""
    try:
        lines = pathlib.Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    return names[0] if names else platform.machine()


def cached(path: pathlib.Path, make: Callable[[], dict], device: str) -> dict:
    """The result stored at ``path``, or ``make()``'s with its wall time and :func:`device_name`,
    stored there atomically first."""
    if path.exists():
        return json.loads(path.read_text())
    start = time.perf_counter()
    result = make()
    result["wall_s"] = round(time.perf_counter() - start, 1)
    result["device"] = device_name(device)
    with atomic_write(path) as f:
        f.write(json.dumps(result).encode())
    return result


def end_of_window(results: dict[str, dict[int, dict]]) -> dict[str, dict[int, float]]:
    """Each agent's end-of-window score per seed: the mean over its last evaluation's episodes."""
    return {agent: {seed: float(np.mean(r["final"])) for seed, r in sorted(by_seed.items())}
            for agent, by_seed in results.items()}


def devices(by_seed: dict[int, dict]) -> str:
    """Which processors ran an agent's seeds, e.g. ``cuda (NVIDIA H100 80GB HBM3): 0, 1; cpu (AMD EPYC): 2``."""
    seeds: dict[str, list[int]] = {}
    for seed, result in sorted(by_seed.items()):
        seeds.setdefault(result.get("device") or "not recorded", []).append(seed)
    return "; ".join(f"{name}: {', '.join(map(str, ids))}" for name, ids in seeds.items())


def gains_over_time(results: dict[str, dict[int, dict]], zero_shot: dict[int, float], agents: list[str]) -> list[str]:
    """Markdown table: each adapting agent's gain over zero-shot at every evaluation of the window,
    paired by seed (mean [95% interval]); bold where the interval excludes zero."""
    minutes = next(iter(results[agents[0]].values()))["minutes"]
    lines = ["gain over zero-shot at each evaluation (minutes of interaction; **bold**: separable from zero):", "",
             "| agent | " + " | ".join(f"{m:.1f}" for m in minutes[1:]) + " |",
             "|---|" + "---:|" * (len(minutes) - 1)]
    for agent in agents:
        cells = []
        for i in range(1, len(minutes)):
            scores = {"zero-shot": zero_shot, agent: {s: r["progress"][i] for s, r in results[agent].items()}}
            gain = intervals.gain_interval(scores, agent)
            shown = f"{gain.mean:+.2f} (one seed)" if gain.n == 1 else \
                f"{gain.mean:+.2f} [{gain.low:+.2f}, {gain.high:+.2f}]"
            cells.append(f"**{shown}**" if gain.excludes_zero() else shown)
        lines.append(f"| {LABELS[agent]} | " + " | ".join(cells) + " |")
    return lines


def summarize(task: str, results: dict[str, dict[int, dict]]) -> list[str]:
    """Markdown lines: each agent's end-of-window progress (mean with its 95% bootstrap interval
    over seeds), its gain over zero-shot, the reward-free recovery, and where each adapting seed
    peaked and ended."""
    final = end_of_window(results)
    lines = [f"{task} ({DEGRADATIONS[task]}), end of the window (mean [95% interval] over seeds):", "",
             "| agent | seeds | progress | per seed | ran on |", "|---|---:|---:|---|---|"]
    for agent, by_seed in final.items():
        per_seed = " / ".join(f"{v:.3f}" for v in by_seed.values())
        lines.append(f"| {LABELS[agent]} | {len(by_seed)} | {intervals.mean_interval(list(by_seed.values()))} "
                     f"| {per_seed} | {devices(results[agent])} |")
    adapting = [a for a in final if a not in (*LEVELS, "zero-shot")]
    if "zero-shot" in final and adapting:
        lines += ["", "| agent | gain over zero-shot | |", "|---|---:|---|"]
        for agent in adapting:
            gain = intervals.gain_interval(final, agent)
            verdict = "separable" if gain.excludes_zero() else ("one seed" if gain.n == 1 else "not separable")
            lines.append(f"| {LABELS[agent]} | {gain} | {verdict} |")
    if {"zero-shot", "privileged"} <= final.keys() and any(m in final for m in REWARD_FREE):
        lines += ["", "| agent | recovery: gain / privileged gain |", "|---|---:|"]
        for method in (m for m in REWARD_FREE if m in final):
            fraction = intervals.recovery_interval(final, method)
            if fraction.defined:
                shown = str(fraction)
            elif len(intervals.paired(final, method, "zero-shot", "privileged")[0]) < 2:
                shown = "undefined (fewer than two seeds)"
            else:
                shown = "undefined (the privileged gain's interval includes zero)"
            lines.append(f"| {LABELS[method]} | {shown} |")
    decaying = [a for a in adapting if a in ADAPTING]
    if "zero-shot" in final and decaying:
        lines += ["", *gains_over_time(results, final["zero-shot"], decaying)]
    if decaying:
        lines += ["", "| agent | seed | peak (minute) | end | peak - end |", "|---|---:|---:|---:|---:|"]
        for agent in decaying:
            for seed, r in sorted(results[agent].items()):
                pf = intervals.peak_and_final(r["minutes"], r["progress"])
                lines.append(f"| {LABELS[agent]} | {seed} | {pf.peak:.3f} ({pf.peak_minutes:.1f}) | {pf.final:.3f} "
                             f"| {pf.decay:.3f} |")
    return lines


def plot(task: str, results: dict[str, dict[int, dict]], minutes: float, path: pathlib.Path) -> None:
    """Evaluated progress against interaction time: each agent's mean over seeds with its 95%
    bootstrap interval as a band, and the nominal and upper-bound levels as lines."""
    fig, ax = plt.subplots(figsize=(6.5, 4.0), dpi=120)
    for agent, by_seed in results.items():
        if agent in LEVELS:
            level = np.mean([np.mean(r["final"]) for r in by_seed.values()])
            ax.axhline(level, color=COLORS[agent], ls="--" if agent == "nominal" else "-.", lw=1,
                       label=f"{LABELS[agent]} ({level:.2f})")
            continue
        times = np.array(next(iter(by_seed.values()))["minutes"])
        mean, low, high = intervals.band(np.array([r["progress"] for r in by_seed.values()], dtype=float))
        style = ":" if agent == "from-scratch" else "-"
        ax.plot(times, mean, style, marker=".", color=COLORS[agent], label=f"{LABELS[agent]}, {len(by_seed)} seed(s)",
                lw=2)
        ax.fill_between(times, low, high, color=COLORS[agent], alpha=0.15, lw=0)
    ax.set(title=f"{task} ({DEGRADATIONS[task]}); bands: 95% interval over seeds",
           xlabel="interaction time after the failure [min]", ylabel="progress, deterministic policy",
           xlim=(0, minutes), ylim=(0, 1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_csvs(out: pathlib.Path, results: dict[str, dict[str, dict[int, dict]]]) -> None:
    """``progress.csv``: the evaluation curves, one row per point; ``summary.csv``: the end-of-window
    scores."""
    curves, finals = [], []
    for task, by_agent in results.items():
        for agent, by_seed in by_agent.items():
            for seed, r in sorted(by_seed.items()):
                curves += [{"task": task, "agent": agent, "seed": seed, "minutes": round(t, 4), "progress": p}
                           for t, p in zip(r.get("minutes", []), r.get("progress", []))]
                finals.append({"task": task, "agent": agent, "seed": seed, "episodes": len(r["final"]),
                               "progress": round(float(np.mean(r["final"])), 4),
                               "std": round(float(np.std(r["final"])), 4), "wall_s": r["wall_s"],
                               "device": r.get("device", "")})
    for name, rows in (("progress.csv", curves), ("summary.csv", finals)):
        if not rows:
            continue
        with open(out / name, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def finished_parts(out: pathlib.Path) -> dict[str, dict[str, dict[int, dict]]]:
    """Every finished (task, agent, seed) in ``out/parts``, by task, agent (in the comparison's order)
    and seed: what the tables, CSVs and plots report, whichever run finished them."""
    results: dict[str, dict[str, dict[int, dict]]] = {}
    for task in DEGRADATIONS:
        for agent in ("nominal", *AGENTS):
            parts = {int(part.stem.rsplit("_seed", 1)[1]): part
                     for part in (out / "parts").glob(f"{task}_{agent}_seed*.json")}
            for seed in sorted(parts):
                result = json.loads(parts[seed].read_text())
                if result.get("format") != PART_FORMAT:
                    raise SystemExit(f"{parts[seed]} was written before the periodic evaluations (its curve is the "
                                     "training episodes'); report it with that version, or run it again")
                results.setdefault(task, {}).setdefault(agent, {})[seed] = result
    return results


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--tasks", nargs="+", choices=sorted(DEGRADATIONS), help="default: the preset's")
    parser.add_argument("--agents", nargs="+", choices=AGENTS, default=list(AGENTS))
    parser.add_argument("--seeds", nargs="+", type=non_negative_int, help="default: the preset's (three)")
    parser.add_argument("--checkpoints", type=pathlib.Path,
                        help="folder of <task>.zip pre-trained agents; missing ones are pre-trained and saved "
                             "there (default: the shipped folder for quick and cpu, ./checkpoints for paper)")
    parser.add_argument("--episodes", type=positive_int,
                        help="fresh episodes of each deterministic evaluation (default: the protocol's 20)")
    parser.add_argument("--device", default="auto", help="torch device of the agents: auto, cpu, cuda")
    parser.add_argument("--out", type=pathlib.Path, help="output folder (default: reproduce_<preset>)")
    parser.add_argument("--report", action="store_true",
                        help="run nothing: tables, CSVs and plots of the parts already finished in --out")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    tasks = args.tasks or list(protocol.tasks)
    seeds = args.seeds or list(protocol.seeds)
    folder = args.checkpoints or (CHECKPOINTS if args.preset in ("quick", "cpu") else pathlib.Path("checkpoints"))
    out = args.out or pathlib.Path(f"reproduce_{args.preset}")
    episodes = args.episodes or protocol.eval_episodes
    for task in [] if args.report else tasks:
        checkpoint = folder / f"{task}.zip"
        if not checkpoint.exists():
            print(f"pre-training {task} -> {checkpoint}", flush=True)
            folder.mkdir(parents=True, exist_ok=True)
            pretrain(protocol, task, protocol.pretrain_steps, protocol.pretrain_envs, 0,
                     device=args.device).save(checkpoint)
        for seed in seeds:
            for agent in ["nominal", *args.agents]:
                if agent == "upper-bound" and seed != seeds[0]:
                    continue  # one reference per task
                if agent == "nominal":
                    make = partial(nominal_scores, checkpoint, task, seed, args.device, episodes)
                elif agent == "upper-bound":
                    make = partial(upper_bound, protocol, task, seed, args.device, episodes, out)
                else:
                    make = partial(run_agent, protocol, task, checkpoint, seed, agent, args.device, episodes)
                result = cached(out / "parts" / f"{task}_{agent}_seed{seed}.json", make, args.device)
                print(f"  {task} seed {seed} {agent:<21} end of window {np.mean(result['final']):.3f}"
                      f"  ({result['wall_s']:.0f} s)", flush=True)
    results = finished_parts(out)
    if not results:
        raise SystemExit(f"no finished parts in {out / 'parts'}")
    report = []
    for task, by_agent in results.items():
        plot(task, by_agent, protocol.minutes, out / f"progress_{task}.png")
        tables = summarize(task, by_agent)
        report += [f"## {task}", "", *tables, "", f"![{task}](progress_{task}.png)", ""]
        print("\n".join(tables) + "\n", flush=True)
    write_csvs(out, results)
    with atomic_write(out / "report.md") as f:
        command = f"python -m experiments.reproduce_paper --preset {args.preset} --out {out} --report"
        f.write("\n".join([f"# The comparison's tables ({args.preset} protocol)", "",
                            f"Made by `{command}` from the finished parts in `parts/`.", "", *report]).encode())
    print(f"wrote {out / 'report.md'}, {out / 'progress.csv'}, {out / 'summary.csv'} and the progress_<task>.png plots")


if __name__ == "__main__":
    main()
