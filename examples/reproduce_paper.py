"""Reproduce the paper's comparison: four agents x tasks x seeds, progress against interaction time.

    python examples/reproduce_paper.py --preset quick                 # PointReach on a CPU
    python examples/reproduce_paper.py --preset paper --device cuda   # the three Newton tasks

Agents, as in the paper's Figure 3: zero-shot (the pre-trained policy, unchanged, on the broken
robot), retrained from scratch on the broken robot with the pre-training budget (a reference line),
privileged adaptation (rewards, whole world model) and reward-free adaptation (the method). Every
adaptation starts from the same pre-trained agent. Writes ``progress.csv`` (task, agent, seed,
minutes, progress) and ``progress.png`` (mean and standard deviation over seeds).
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from adapt import SHIPPED, adapt, load_for_adaptation
from pretrain import pretrain
from protocol import PROTOCOLS, Protocol, select_protocol
from tasks import DEGRADATIONS

from sb3_dreamer.evaluation import EpisodeScore, evaluate_progress, track_progress

AGENTS = ("zero-shot", "from scratch", "privileged", "reward-free")
COLORS = {"zero-shot": "tab:red", "from scratch": "tab:gray", "privileged": "tab:blue", "reward-free": "tab:green"}


def curve(episodes: list[EpisodeScore], minutes: float, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean episode score in ``points`` equal windows of interaction time (NaN where none ended)."""
    edges = np.linspace(0.0, minutes, points + 1)
    t = np.array([e.minutes for e in episodes])
    score = np.array([e.score for e in episodes])
    window = np.clip(np.searchsorted(edges, t, side="left") - 1, 0, points - 1)
    means = np.array([score[window == i].mean() if np.any(window == i) else np.nan for i in range(points)])
    return edges[1:], means


def run_seed(protocol: Protocol, task: str, checkpoint: pathlib.Path, seed: int, agents: list[str],
             device: str, scratch_steps: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each requested agent's progress curve for one seed."""
    curves = {}
    for agent in agents:
        start = time.perf_counter()
        if agent == "from scratch":
            model = pretrain(protocol, task, scratch_steps, protocol.pretrain_envs, seed, broken=True, device=device)
            _, env = load_for_adaptation(checkpoint, task, seed, device)
            final = evaluate_progress(model, env, 20).mean()
            times = np.linspace(0.0, protocol.minutes, protocol.curve_points + 1)[1:]
            curves[agent] = (times, np.full_like(times, final))
        else:
            model, env = load_for_adaptation(checkpoint, task, seed, device)
            if agent == "zero-shot":
                episodes = track_progress(model, env, protocol.minutes).episodes
            else:
                episodes = adapt(model, env, protocol, agent).tracker.episodes
            curves[agent] = curve(episodes, protocol.minutes, protocol.curve_points)
        elapsed = time.perf_counter() - start
        print(f"  {task} seed {seed} {agent:<13} final {curves[agent][1][-1]:.3f}  ({elapsed:.0f} s)", flush=True)
    return curves


def plot(rows: list[dict], tasks: list[str], agents: list[str], path: pathlib.Path) -> None:
    """One panel per task: each agent's mean over seeds with its standard deviation shaded."""
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.4), dpi=120, squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for agent in agents:
            mine = [r for r in rows if r["task"] == task and r["agent"] == agent]
            times = np.array(sorted({r["minutes"] for r in mine}))
            values = np.array([[r["progress"] for r in mine if r["minutes"] == t] for t in times])
            mean, std = np.nanmean(values, axis=1), np.nanstd(values, axis=1)
            style = "--" if agent == "from scratch" else "-"
            ax.plot(times, mean, style, color=COLORS[agent], label=agent, lw=2)
            ax.fill_between(times, mean - std, mean + std, color=COLORS[agent], alpha=0.2, lw=0)
        seeds = len({r["seed"] for r in rows if r["task"] == task})
        ax.set(title=f"{task} ({DEGRADATIONS[task]}), {seeds} seeds", xlabel="interaction time [min]",
               ylabel="task progress", ylim=(0, 1))
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="quick")
    parser.add_argument("--tasks", nargs="+", choices=sorted(DEGRADATIONS), help="default: the preset's")
    parser.add_argument("--agents", nargs="+", choices=AGENTS, default=list(AGENTS))
    parser.add_argument("--seeds", nargs="+", type=int, help="default: the preset's (three)")
    parser.add_argument("--checkpoints", type=pathlib.Path,
                        help="folder of <task>.zip pre-trained agents; missing ones are pre-trained and saved "
                             "there (default: the shipped folder for quick, ./checkpoints for paper)")
    parser.add_argument("--scratch-steps", type=int, help="budget of the from-scratch agent (default: pre-training's)")
    parser.add_argument("--device", default="auto", help="torch device of the agents: auto, cpu, cuda")
    parser.add_argument("--out", type=pathlib.Path, help="output folder (default: reproduce_<preset>)")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    tasks = args.tasks or list(protocol.tasks)
    seeds = args.seeds or list(protocol.seeds)
    folder = args.checkpoints or (SHIPPED.parent if args.preset == "quick" else pathlib.Path("checkpoints"))
    out = args.out or pathlib.Path(f"reproduce_{args.preset}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for task in tasks:
        checkpoint = folder / f"{task}.zip"
        if not checkpoint.exists():
            print(f"pre-training {task} -> {checkpoint}", flush=True)
            folder.mkdir(parents=True, exist_ok=True)
            pretrain(protocol, task, protocol.pretrain_steps, protocol.pretrain_envs, 0,
                     device=args.device).save(checkpoint)
        for seed in seeds:
            curves = run_seed(protocol, task, checkpoint, seed, args.agents, args.device,
                              args.scratch_steps or protocol.pretrain_steps)
            for agent, (times, progress) in curves.items():
                rows += [{"task": task, "agent": agent, "seed": seed, "minutes": round(float(t), 4),
                          "progress": float(p)} for t, p in zip(times, progress)]
    with open(out / "progress.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["task", "agent", "seed", "minutes", "progress"])
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, tasks, args.agents, out / "progress.png")
    print(f"wrote {out / 'progress.csv'} and {out / 'progress.png'}")


if __name__ == "__main__":
    main()
