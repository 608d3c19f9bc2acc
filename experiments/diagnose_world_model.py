"""Open-loop prediction error of a pre-trained world model on the broken robot, before and after
reward-free adaptation.

    python -m experiments.diagnose_world_model                        # shipped orbital agent, cpu protocol
    python -m experiments.diagnose_world_model --freeze anchored \
        --out docs/results/world_model/OrbitalNavigation-v0_anchored  # KL + reconstruction (ours)
    python -m experiments.diagnose_world_model --preset quick --context 5 --horizon 10 --every 100  # PointReach

Real trajectories are recorded once with the pre-trained policy on the nominal and on the broken
robot (nominal physics, fixed seed); the world model observes ``--context`` steps of each and
predicts ``--horizon`` more from the actions taken (``sb3_dreamer.diagnostics``). The broken
trajectories are scored before and after adapting reward-free on one broken world with the
preset's protocol, and every ``--every`` steps while adapting (``OpenLoopCallback``). Writes
``<out>.csv`` (error per open-loop step and key), ``<out>_history.csv`` and ``<out>.png``.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import matplotlib

from experiments.adaptation import CHECKPOINTS
from experiments.cli import non_negative_int, positive_float, positive_int

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from experiments.protocol import PROTOCOLS, select_protocol
from experiments.tasks import DEGRADATIONS, make_env
from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import control_dt, steps_for
from sb3_dreamer.diagnostics import OpenLoopCallback, OpenLoopPrediction, collect_trajectories, open_loop_prediction


def write_csv(path: pathlib.Path, results: dict[str, OpenLoopPrediction]) -> None:
    """One row per open-loop step and observation key, one column per result."""
    first = next(iter(results.values()))
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["key", "step", *results])
        for key in first.actual:
            for h in range(first.horizon):
                writer.writerow([key, h + 1, *(f"{r.error[key][h]:.5g}" for r in results.values())])


def plot(path: pathlib.Path, title: str, results: dict[str, OpenLoopPrediction],
         history: list[tuple[int, dict[str, float]]], control_dt: float) -> None:
    """Error per open-loop step for each key and result; mean error against adaptation time."""
    keys = list(next(iter(results.values())).actual)
    fig, axes = plt.subplots(1, len(keys) + 1, figsize=(4.2 * (len(keys) + 1), 3.4), dpi=110)
    styles = {"nominal robot": ("tab:blue", "-"), "broken, before": ("tab:red", "-"),
              "broken, after": ("tab:green", "-")}
    for ax, key in zip(axes[:-1], keys):
        for name, result in results.items():
            color, style = styles.get(name, (None, "-"))
            steps = np.arange(1, result.horizon + 1)
            ax.plot(steps * control_dt, result.error[key], style, color=color, label=name)
        ax.set_title(f"'{key}': open-loop error", fontsize=10)
        ax.set_xlabel("seconds predicted ahead")
        ax.set_ylabel("mean abs error")
        ax.legend(fontsize=8)
    ax = axes[-1]
    minutes = np.array([steps for steps, _ in history]) * control_dt / 60.0
    for key in keys:
        ax.plot(minutes, [errors[key] for _, errors in history], "o-", label=key)
    ax.set_title("broken robot, mean over the horizon", fontsize=10)
    ax.set_xlabel("minutes of reward-free adaptation")
    ax.set_ylabel("mean abs error")
    ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PROTOCOLS), default="cpu")
    parser.add_argument("--task", choices=sorted(DEGRADATIONS), help="default: the preset's first task with a "
                        "shipped agent (OrbitalNavigation-v0 for cpu)")
    parser.add_argument("--checkpoint", type=pathlib.Path, help="default: examples/checkpoints/<task>.zip")
    parser.add_argument("--minutes", type=positive_float, default=1.0, help="minutes of reward-free interaction")
    parser.add_argument("--context", type=positive_int, default=10, help="observed steps before predicting")
    parser.add_argument("--horizon", type=positive_int, default=40, help="open-loop steps")
    parser.add_argument("--worlds", type=positive_int, default=8, help="worlds recording the trajectories")
    parser.add_argument("--sequences", type=positive_int, default=32, help="trajectories scored")
    parser.add_argument("--every", type=positive_int, default=150, help="score while adapting every N steps")
    parser.add_argument("--freeze", help="FreezePolicy preset (default: the preset's)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--compile", action="store_true", help="compiled update loops (the cpu protocol's; "
                        "a minute of compiling, worth it for adaptations over ~5 minutes)")
    parser.add_argument("--out", type=pathlib.Path, help="default: docs/results/world_model/<task>")
    args = parser.parse_args(argv)

    protocol = select_protocol(args.preset)
    freeze = args.freeze or protocol.freeze
    task = args.task or next(t for t in protocol.tasks if (CHECKPOINTS / f"{t}.zip").exists())
    checkpoint = args.checkpoint or CHECKPOINTS / f"{task}.zip"
    out = args.out or pathlib.Path("docs/results/world_model") / task
    broken = make_env(task, broken=True, num_envs=1, seed=args.seed, randomize=False, device="cpu")
    model = DreamerV3.load(checkpoint, env=broken, device="cpu", compile=args.compile)
    model.set_random_seed(args.seed)
    length = args.context + args.horizon
    record = {name: make_env(task, broken=name != "nominal", num_envs=args.worlds, seed=args.seed + 1,
                             randomize=False, device="cpu") for name in ("nominal", "broken")}
    data = {name: collect_trajectories(model, env, length, args.sequences) for name, env in record.items()}
    results = {"nominal robot": open_loop_prediction(model, data["nominal"], args.context, args.horizon),
               "broken, before": open_loop_prediction(model, data["broken"], args.context, args.horizon)}

    watch = OpenLoopCallback(every=args.every, context=args.context, horizon=args.horizon,
                             trajectories=data["broken"])
    watch.history.append((0, results["broken, before"].mean_error))
    start = time.perf_counter()
    model.reward_free_adapt(broken, minutes=args.minutes, train_ratio=protocol.train_ratio, freeze=freeze,
                            world_model_lr=protocol.world_model_lr, actor_critic_lr=protocol.actor_critic_lr,
                            action_noise=protocol.action_noise, callback=watch, log_interval=None)
    elapsed = time.perf_counter() - start
    results["broken, after"] = open_loop_prediction(model, data["broken"], args.context, args.horizon)
    watch.history.append((steps_for(broken, args.minutes, None), results["broken, after"].mean_error))

    out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(out.with_suffix(".csv"), results)
    with open(out.parent / f"{out.name}_history.csv", "w", newline="") as f:
        writer = csv.writer(f)
        keys = list(results["broken, after"].actual)
        writer.writerow(["adaptation_steps", *keys])
        writer.writerows([[s, *(f"{e[k]:.5g}" for k in keys)] for s, e in watch.history])
    plot(out.with_suffix(".png"), f"{task} with {DEGRADATIONS[task]}: {args.minutes:g} min reward-free "
         f"({args.preset} protocol, freeze={freeze})", results, watch.history, control_dt(broken))
    print(f"{task} with {DEGRADATIONS[task]}: reward-free adaptation for {args.minutes:g} minutes ({elapsed:.0f} s); "
          f"open-loop error over {args.horizon} steps after {args.context} observed, {args.sequences} trajectories")
    for name, result in results.items():
        print(f"  {name:16s} " + "  ".join(f"{k} {v:.4f}" for k, v in result.mean_error.items()))
    print(f"wrote {out.with_suffix('.csv')}, {out.parent / (out.name + '_history.csv')}, {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
