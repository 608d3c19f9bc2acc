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
  interaction budget and training ratio as the adapting agents.

Every adapting agent starts from the same pre-trained one. Curves are the progress of the episodes
played while adapting (exploration noise on); the end-of-window score is the deterministic policy
on fresh episodes of the broken robot, beside the pre-trained agent's on the nominal robot. Each
finished (task, agent, seed) is kept in ``<out>/parts/`` so an interrupted run continues where it
stopped. From every finished part there (whichever run made it), writes ``progress.csv`` (task,
agent, seed, minutes, progress), ``summary.csv`` (end-of-window scores per seed) and
``progress_<task>.png`` (mean and standard deviation over seeds), and
prints per task the end-of-window table, each agent's gain over zero-shot and the reward-free
recovery: its gain as a fraction of the privileged agent's (undefined where the failure barely
hurts, so the privileged agent has little to gain). ``--report`` runs nothing and reports the
parts already finished.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import time
from collections.abc import Callable
from functools import partial

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.adaptation import CHECKPOINTS, adapt, adaptation_env, evaluation_env, load_for_adaptation
from experiments.cli import non_negative_int, positive_int
from experiments.pretraining import policy_for, pretrain
from experiments.protocol import PROTOCOLS, Protocol, select_protocol
from experiments.tasks import DEGRADATIONS
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import steps_for
from sb3_dreamer.evaluation import EpisodeScore, ProgressCallback, evaluate_progress, track_progress
from sb3_dreamer.files import atomic_write

#: Agent -> (adaptation mode, freeze preset, whether the policy anchor is on); zero-shot and
#: from-scratch do not adapt.
ADAPTING = {"privileged": ("privileged", "all", False), "reward-free": ("reward-free", "dynamics", False),
            "reward-free-anchored": ("reward-free", "anchored", False),
            "reward-free-policy-anchor": ("reward-free", "dynamics", True),
            "reward-free-anchored-policy-anchor": ("reward-free", "anchored", True)}
AGENTS = ("zero-shot", "privileged", "reward-free", "reward-free-anchored", "reward-free-policy-anchor",
          "reward-free-anchored-policy-anchor", "from-scratch")
#: The reward-free agents, whose recovery is reported.
REWARD_FREE = tuple(agent for agent, (mode, _, _) in ADAPTING.items() if mode == "reward-free")
LABELS = {"zero-shot": "zero-shot", "privileged": "privileged (rewards, all trainable)",
          "reward-free": 'reward-free, "dynamics" (paper)', "reward-free-anchored": 'reward-free, "anchored" (ours)',
          "reward-free-policy-anchor": 'reward-free, "dynamics" + policy anchor (ours)',
          "reward-free-anchored-policy-anchor": 'reward-free, "anchored" + policy anchor (ours)',
          "from-scratch": "from scratch, same budget", "nominal": "pre-trained, nominal robot"}
COLORS = {"zero-shot": "tab:red", "privileged": "tab:blue", "reward-free": "tab:green",
          "reward-free-anchored": "tab:olive", "reward-free-policy-anchor": "tab:purple",
          "reward-free-anchored-policy-anchor": "tab:brown",
          "from-scratch": "tab:gray", "nominal": "black"}


def curve(episodes: list[EpisodeScore], minutes: float, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean episode score in ``points`` equal windows of interaction time (NaN where none ended)."""
    edges = np.linspace(0.0, minutes, points + 1)
    t = np.array([e.minutes for e in episodes])
    score = np.array([e.score for e in episodes])
    window = np.clip(np.searchsorted(edges, t, side="left") - 1, 0, points - 1)
    means = np.array([score[window == i].mean() if np.any(window == i) else np.nan for i in range(points)])
    return edges[1:], means


def from_scratch(protocol: Protocol, task: str, env, seed: int, minutes: float,
                 device: str) -> tuple[DreamerV3, ProgressCallback]:
    """A new agent of the protocol's model for ``task`` trained with rewards on ``env`` for ``minutes``
    of interaction at the adaptation's training ratio: what the adapting agents' budget buys without
    pre-training."""
    settings = {**protocol.model_for(task), "train_ratio": protocol.train_ratio}
    model = DreamerV3(policy_for(env.observation_space), env, seed=seed, device=device, **settings)
    progress = ProgressCallback()
    model.learn(steps_for(env, minutes, None), callback=progress)
    return model, progress


def run_agent(protocol: Protocol, task: str, checkpoint: pathlib.Path, seed: int, agent: str,
              device: str, episodes: int) -> dict:
    """One agent's curve over the window and its end-of-window scores, for one seed."""
    minutes = protocol.minutes
    if agent == "from-scratch":
        model, progress = from_scratch(protocol, task, adaptation_env(task, seed, device), seed, minutes, device)
        played = progress.tracker.episodes
    else:
        model, env = load_for_adaptation(checkpoint, task, seed, device)
        if agent == "zero-shot":
            played = track_progress(model, env, minutes).episodes
        else:
            mode, freeze, anchored = ADAPTING[agent]
            anchor = protocol.policy_anchor if anchored else 0.0
            played = adapt(model, env, protocol, mode, freeze=freeze, policy_anchor=anchor).tracker.episodes
    times, means = curve(played, minutes, protocol.curve_points)
    final = evaluate_progress(model, evaluation_env(task, True, seed, device), episodes)
    return {"minutes": times.tolist(), "progress": means.tolist(), "final": final.tolist()}


def nominal_scores(checkpoint: pathlib.Path, task: str, seed: int, device: str, episodes: int) -> dict:
    """The pre-trained agent on the nominal robot: the level adaptation tries to get back to."""
    env = evaluation_env(task, False, seed, device)
    model = DreamerV3.load(checkpoint, env=env, device=device)
    model.set_random_seed(seed)
    return {"minutes": [], "progress": [], "final": evaluate_progress(model, env, episodes).tolist()}


def cached(path: pathlib.Path, make: Callable[[], dict]) -> dict:
    """The result stored at ``path``, or ``make()``'s with its wall time, stored there atomically first."""
    if path.exists():
        return json.loads(path.read_text())
    start = time.perf_counter()
    result = make()
    result["wall_s"] = round(time.perf_counter() - start, 1)
    with atomic_write(path) as f:
        f.write(json.dumps(result).encode())
    return result


#: Below this gain of the privileged agent over zero-shot (task progress) the failure has barely
#: hurt, and a recovery fraction would divide noise by noise: it is left undefined (NaN).
MIN_GAIN = 0.05


def recovery(final: dict[str, dict[int, float]], method: str) -> dict[int, float]:
    """Per seed that all three agents finished, the gain of ``method`` over zero-shot as a fraction
    of the privileged agent's gain (NaN where that gain is under ``MIN_GAIN``)."""
    seeds = sorted(final[method].keys() & final["zero-shot"].keys() & final["privileged"].keys())
    fractions = {}
    for s in seeds:
        gain = final["privileged"][s] - final["zero-shot"][s]
        fractions[s] = (final[method][s] - final["zero-shot"][s]) / gain if gain >= MIN_GAIN else float("nan")
    return fractions


def summarize(task: str, results: dict[str, dict[int, dict]]) -> list[str]:
    """Markdown lines: each agent's end-of-window progress (mean +- std over its seeds) and the
    reward-free recovery."""
    final = {agent: {seed: float(np.mean(r["final"])) for seed, r in sorted(by_seed.items())}
             for agent, by_seed in results.items()}
    lines = [f"{task} ({DEGRADATIONS[task]}), end of the window:", "",
             "| agent | seeds | progress | per seed |", "|---|---:|---:|---|"]
    for agent, by_seed in final.items():
        values = np.array(list(by_seed.values()))
        per_seed = " / ".join(f"{v:.3f}" for v in values)
        lines.append(f"| {LABELS[agent]} | {len(values)} | {values.mean():.3f} +- {values.std():.3f} | {per_seed} |")
    if "zero-shot" in final:
        lines.append("")
        for agent in [a for a in final if a not in ("nominal", "zero-shot")]:
            gains = np.array([v - final["zero-shot"][s] for s, v in final[agent].items() if s in final["zero-shot"]])
            lines.append(f"gain of {LABELS[agent]} over zero-shot: {gains.mean():+.3f} +- {gains.std():.3f}")
    if {"zero-shot", "privileged"} <= final.keys():
        for method in REWARD_FREE:
            if method in final:
                r = recovery(final, method)
                per_seed = " / ".join(f"{v:.2f}" for v in r.values())
                mean = (f"{np.nanmean(list(r.values())):.2f} of the privileged gain"
                        if np.isfinite(list(r.values())).any() else "undefined")
                lines.append(f"recovery of {LABELS[method]}: {mean} (per seed {per_seed}; undefined where the "
                             f"privileged gain is under {MIN_GAIN})")
    return lines


def plot(task: str, results: dict[str, dict[int, dict]], minutes: float, path: pathlib.Path) -> None:
    """Progress against interaction time: each agent's mean over seeds with its standard deviation
    shaded, and the pre-trained agent's nominal level as a dashed line."""
    fig, ax = plt.subplots(figsize=(6.5, 4.0), dpi=120)
    for agent, by_seed in results.items():
        if agent == "nominal":
            level = np.mean([np.mean(r["final"]) for r in by_seed.values()])
            ax.axhline(level, color=COLORS[agent], ls="--", lw=1, label=f"{LABELS[agent]} ({level:.2f})")
            continue
        times = np.array(next(iter(by_seed.values()))["minutes"])
        values = np.array([r["progress"] for r in by_seed.values()], dtype=float)
        # Long episodes (traversal: 2 min) leave window bins where no seed finished one: drawn through.
        done = np.isfinite(values).any(axis=0)
        times, values = times[done], values[:, done]
        mean, std = np.nanmean(values, axis=0), np.nanstd(values, axis=0)
        style = ":" if agent == "from-scratch" else "-"
        ax.plot(times, mean, style, marker=".", color=COLORS[agent], label=f"{LABELS[agent]}, {len(values)} seed(s)",
                lw=2)
        ax.fill_between(times, mean - std, mean + std, color=COLORS[agent], alpha=0.15, lw=0)
    ax.set(title=f"{task} ({DEGRADATIONS[task]})", xlabel="interaction time after the failure [min]",
           ylabel="episode progress while adapting", xlim=(0, minutes), ylim=(0, 1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_csvs(out: pathlib.Path, results: dict[str, dict[str, dict[int, dict]]]) -> None:
    """``progress.csv``: the curves, one row per point; ``summary.csv``: the end-of-window scores."""
    curves, finals = [], []
    for task, by_agent in results.items():
        for agent, by_seed in by_agent.items():
            for seed, r in sorted(by_seed.items()):
                curves += [{"task": task, "agent": agent, "seed": seed, "minutes": round(t, 4), "progress": p}
                           for t, p in zip(r["minutes"], r["progress"])]
                finals.append({"task": task, "agent": agent, "seed": seed, "episodes": len(r["final"]),
                               "progress": round(float(np.mean(r["final"])), 4),
                               "std": round(float(np.std(r["final"])), 4), "wall_s": r["wall_s"]})
    for name, rows in (("progress.csv", curves), ("summary.csv", finals)):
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
                results.setdefault(task, {}).setdefault(agent, {})[seed] = json.loads(parts[seed].read_text())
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
    parser.add_argument("--episodes", type=positive_int, default=10,
                        help="deterministic episodes of each end-of-window score")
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
    for task in [] if args.report else tasks:
        checkpoint = folder / f"{task}.zip"
        if not checkpoint.exists():
            print(f"pre-training {task} -> {checkpoint}", flush=True)
            folder.mkdir(parents=True, exist_ok=True)
            pretrain(protocol, task, protocol.pretrain_steps, protocol.pretrain_envs, 0,
                     device=args.device).save(checkpoint)
        for seed in seeds:
            for agent in ["nominal", *args.agents]:
                make = (partial(nominal_scores, checkpoint, task, seed, args.device, args.episodes)
                        if agent == "nominal" else
                        partial(run_agent, protocol, task, checkpoint, seed, agent, args.device, args.episodes))
                result = cached(out / "parts" / f"{task}_{agent}_seed{seed}.json", make)
                print(f"  {task} seed {seed} {agent:<21} end of window {np.mean(result['final']):.3f}"
                      f"  ({result['wall_s']:.0f} s)", flush=True)
    results = finished_parts(out)
    if not results:
        raise SystemExit(f"no finished parts in {out / 'parts'}")
    for task, by_agent in results.items():
        plot(task, by_agent, protocol.minutes, out / f"progress_{task}.png")
        print("\n".join(summarize(task, by_agent)) + "\n", flush=True)
    write_csvs(out, results)
    print(f"wrote {out / 'progress.csv'}, {out / 'summary.csv'} and the progress_<task>.png plots")


if __name__ == "__main__":
    main()
