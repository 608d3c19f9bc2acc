"""Throughput of the DreamerV3 update, or (with --env) of a Newton task.

Agent: updates/s and replayed steps/s for a model size on a device, plus the split of one eager
update between the world model and behaviour (imagination, actor, critic)::

    python -m experiments.benchmark --size size1m --device cuda
    python -m experiments.benchmark --size debug --batch-size 8 --batch-length 32 --device cpu
    python -m experiments.benchmark --size debug --batch-size 8 --batch-length 32 --device cpu --image 64

Learn: ``--learn`` times ``DreamerV3.learn`` of the ``cpu`` protocol's model on ``Pendulum-v1``
(one env, the protocol's adaptation ratio of 128: one update per two env steps, so the updates
bound it) and reports updates/s after a warm-up learn that includes the compilation. With
``--baseline DIR`` (a checkout of an older revision, e.g. ``git worktree add .dev/baseline REV``)
the same measurement runs on DIR's code too; the rounds alternate the two, so that a shared
machine's load hits both alike, and the figure to report is the median over rounds of ours over
the baseline's updates/s. Each side runs in a worker process of its own (:class:`Worker`), ours
on this checkout, with the same measuring code::

    python -m experiments.benchmark --learn --baseline .dev/baseline --threads 1 --steps 500

Env: ``--env`` hands the remaining arguments to ``experiments/env_benchmark.py``::

    python -m experiments.benchmark --env OrbitalNavigation-v0 --device cpu --worlds 1 64 512
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from experiments.cli import non_negative_int, positive_int
from experiments.protocol import CPU
from sb3_dreamer import DreamerV3
from sb3_dreamer.observations import ObservationSpec
from sb3_dreamer.update import LossScales, dreamer_loss
from sb3_dreamer.world_model import Latent

#: The root of this checkout: the code "ours" is.
ROOT = Path(__file__).resolve().parents[1]


class _ShapeEnv(gym.Env):
    """An env that only carries spaces: the benchmark fills the replay directly. With ``image``
    pixels a side, it observes a channel-first RGB image instead of ``obs_dim`` numbers."""

    def __init__(self, obs_dim: int, action_dim: int, image: int = 0) -> None:
        if image:
            self.observation_space = spaces.Box(0, 255, (3, image, image), np.uint8)
        else:
            self.observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def _random_observation(n: int, spec: ObservationSpec, gen: torch.Generator) -> torch.Tensor:
    if spec.image:
        return torch.randint(0, 256, (n, *spec.shape), generator=gen, dtype=torch.uint8)
    return torch.randn(n, *spec.shape, generator=gen)


def _fill_replay(model: DreamerV3, steps: int) -> None:
    replay, policy = model.replay_buffer, model.policy
    gen = torch.Generator(device="cpu").manual_seed(0)
    for t in range(steps):
        record = {k: _random_observation(replay.n_envs, spec, gen) for k, spec in policy.obs_specs.items()}
        record.update(
            action=torch.rand(replay.n_envs, policy.action_dim, generator=gen) * 2 - 1,
            reward=torch.randn(replay.n_envs, generator=gen),
            is_first=torch.full((replay.n_envs,), t % 500 == 0),
            is_last=torch.zeros(replay.n_envs, dtype=torch.bool),
            is_terminal=torch.zeros(replay.n_envs, dtype=torch.bool),
            # Zero latents: what the update costs does not depend on their values.
            deter=torch.zeros(replay.n_envs, replay.data["deter"].shape[-1]),
            stoch=torch.zeros(replay.n_envs, replay.data["stoch"].shape[-1]),
        )
        replay.add(record)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_split(model: DreamerV3, repeats: int) -> tuple[float, float]:
    """Seconds per eager world-model step and per eager behaviour step (forward + backward).

    The world-model part is its loss alone; the behaviour part (imagination, actor, critic and
    the replay value loss) is the full loss minus that.
    """
    policy = model.policy
    batch, _ = model.replay_buffer.sample(model.batch_size, model.batch_length + 1)
    amp = model._updater.amp
    device = model.device
    size = policy.model_size
    start = Latent(batch["deter"][:, 0], batch["stoch"][:, 0].reshape(model.batch_size, size.stoch, size.classes))
    seq = {k: v[:, 1:] for k, v in batch.items() if k not in ("deter", "stoch", "action")}

    def world_model_loss() -> torch.Tensor:
        return policy.world_model.loss(seq, start, batch["action"][:, :-1], LossScales().world_model()).loss

    def full_loss() -> torch.Tensor:
        return dreamer_loss(policy, batch, LossScales())[0]

    def run(loss_fn) -> float:
        _sync(device)
        begin = time.perf_counter()
        for _ in range(repeats):
            policy.optimizer.zero_grad(set_to_none=True)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                loss = loss_fn()
            loss.backward()
        _sync(device)
        return (time.perf_counter() - begin) / repeats

    run(full_loss)
    world = run(world_model_loss)
    total = run(full_loss)
    return world, max(total - world, 0.0)


def agent_benchmark(args: argparse.Namespace) -> None:
    torch.manual_seed(0)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    model = DreamerV3(
        "CnnPolicy" if args.image else "MlpPolicy",
        _ShapeEnv(args.obs_dim, args.action_dim, args.image),
        size=args.size,
        batch_size=args.batch_size,
        batch_length=args.batch_length,
        buffer_size=max(10_000, 4 * args.batch_length),
        config={"imag_last": args.imag_last} if args.imag_last else None,
        cuda_graph=False if args.no_cuda_graph else None,
        amp=False if args.no_amp else None,
        compile=args.compile,
        device=device,
        seed=0,
    )
    _fill_replay(model, max(1_000, 4 * args.batch_length))
    model.train(args.warmup)
    _sync(device)
    start = time.perf_counter()
    model.train(args.updates)
    _sync(device)
    seconds = (time.perf_counter() - start) / args.updates
    world, behaviour = _time_split(model, max(3, args.updates // 10))
    params = sum(p.numel() for p in model.policy.parameters())
    cpu = f"{platform.processor() or 'cpu'} ({torch.get_num_threads()} threads)"
    hardware = torch.cuda.get_device_name(device) if device.type == "cuda" else cpu
    mode = "cuda-graph" if model._updater.cuda_graph else "eager"
    mode += "+bf16" if model._updater.amp else "+fp32"
    mode += "+compile" if model._updater.compile else ""
    print(f"hardware: {hardware}; torch {torch.__version__}")
    observed = f"{args.image}x{args.image}x3" if args.image else f"{args.obs_dim}-D"
    print(f"{'size':>8} {'obs':>9} {'params':>9} {'batch':>7} {'mode':>24} {'ms/update':>10} {'updates/s':>10} "
          f"{'replayed steps/s':>17} {'world model ms':>15} {'behaviour ms':>13}")
    print(f"{args.size:>8} {observed:>9} {params / 1e6:>8.2f}M {args.batch_size:>3}x{args.batch_length:<3} {mode:>24} "
          f"{seconds * 1e3:>10.2f} {1 / seconds:>10.1f} {args.batch_size * args.batch_length / seconds:>17.0f} "
          f"{world * 1e3:>15.2f} {behaviour * 1e3:>13.2f}")


# ----- workers: another checkout's code, in a process of its own ---------------------------------

#: The start of every worker's source. Answers go out on a private copy of the stdout pipe and
#: fd 1 itself is pointed at stderr, so nothing the library prints (from Python or C) can be taken
#: for an answer. Then it checks that ``sb3_dreamer`` comes from the checkout it was started on.
_WORKER_HEAD = """
import json, os, sys
answers = os.fdopen(os.dup(1), "w")
os.dup2(2, 1)
root = os.path.realpath(sys.argv[1])
options = json.loads(sys.argv[2])


def check_imported_from_root(module):
    found = os.path.realpath(module.__file__)
    if os.path.commonpath([root, found]) != root:
        sys.exit(f"worker on {root}: {module.__name__} was imported from {found}, not from {root}")


import sb3_dreamer

check_imported_from_root(sb3_dreamer)
"""

#: The end of every worker's source, after its task has defined ``serve(count)``: one JSON line
#: once set up (where ``sb3_dreamer`` came from), then one per request line ``count``.
_WORKER_TAIL = """
answers.write(json.dumps({"sb3_dreamer": os.path.dirname(sb3_dreamer.__file__)}) + "\\n")
answers.flush()
for line in sys.stdin:
    answers.write(json.dumps(serve(int(line))) + "\\n")
    answers.flush()
"""


def check_checkout(path: str | os.PathLike, files: tuple[str, ...] = ("sb3_dreamer/__init__.py",)) -> Path:
    """``path`` as an absolute path if it is a checkout of this repository holding ``files``;
    ValueError otherwise."""
    root = Path(path).expanduser().resolve()
    if not root.is_dir():
        raise ValueError(f"--baseline {path}: no such directory (expected a checkout of this repository, "
                         "e.g. from `git worktree add .dev/baseline REV`)")
    missing = [name for name in files if not (root / name).is_file()]
    if missing:
        raise ValueError(f"--baseline {path} is not a checkout of this repository: missing {', '.join(missing)}")
    return root


def revision(root: Path) -> str | None:
    """The short git commit checked out at ``root``, to record what was measured; None unless ``root``
    is a checkout's top (a plain folder inside another checkout, e.g. a ``git archive``, is not that
    checkout's commit)."""
    result = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel", "--short", "HEAD"],
                            capture_output=True, text=True, check=False)
    lines = result.stdout.split()
    if len(lines) != 2 or Path(lines[0]).resolve() != Path(root).resolve():
        return None
    return lines[1]


class Worker:
    """A Python process running ``task`` on the code of checkout ``root``, answering requests.

    Two versions of ``sb3_dreamer`` cannot share a process, so each gets its own: started in
    ``root`` with ``root`` first on ``PYTHONPATH`` (its ``sb3_dreamer`` and ``experiments``), it runs
    ``task`` with ``options`` (a JSON-able dict) in scope; ``task`` defines ``serve(count)``, whose
    JSON answer each call ``worker(count)`` returns. Its stderr (and anything it prints) passes
    through to ours; an exit, e.g. on an error, raises RuntimeError here.
    """

    def __init__(self, root: Path, task: str, options: dict[str, Any]) -> None:
        self.root = root
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
        self.process = subprocess.Popen([sys.executable, "-c", _WORKER_HEAD + task + _WORKER_TAIL, str(root),
                                         json.dumps(options)], cwd=root, env=env, stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True)
        try:
            self.sb3_dreamer = self._answer()["sb3_dreamer"]
        except BaseException:
            self.close()
            raise

    def _answer(self) -> Any:
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker on {self.root} exited with code {self.process.wait()} "
                               "(its error is above, on stderr)")
        return json.loads(line)

    def __call__(self, count: int) -> Any:
        self.process.stdin.write(f"{count}\n")
        self.process.stdin.flush()
        return self._answer()

    def close(self) -> None:
        """End the process: its requests end with its stdin; killed if it does not exit in 60 s."""
        with contextlib.suppress(BrokenPipeError):
            self.process.stdin.close()
        try:
            self.process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.process.stdout.close()

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def round_order(names: list[str], round_index: int) -> list[str]:
    """``names`` in even rounds, reversed in odd ones: a drift in the machine's load hits all alike."""
    return names if round_index % 2 == 0 else names[::-1]


# ----- learn throughput ------------------------------------------------------------------------

#: The learn benchmark's worker task: only ``DreamerV3(...)``, ``.learn(...)`` and the update
#: counter, which every revision has. Per request ``steps``: [updates made, wall seconds] of
#: ``learn(steps)``, continuing where the last one stopped.
LEARN_TASK = """
import time

import gymnasium as gym
import torch

from sb3_dreamer import DreamerV3

torch.set_num_threads(options["threads"])
torch.manual_seed(0)
model = DreamerV3("MlpPolicy", gym.make(options["env"]), seed=0, device=options["device"], **options["model"])


def serve(steps):
    before = model._n_updates
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return [model._n_updates - before, time.perf_counter() - start]
"""

#: The env the learn benchmark learns (1 env; its updates, not its physics, set the pace).
LEARN_ENV = "Pendulum-v1"


def learn_model(args: argparse.Namespace) -> dict[str, Any]:
    """The ``cpu`` protocol's model arguments, training at the protocol's adaptation ratio from the
    first full sequence on, with a replay just big enough for the run."""
    steps = args.warmup_steps + args.rounds * args.steps
    return dict(CPU.model, size=args.size, train_ratio=CPU.train_ratio, learning_starts=0,
                buffer_size=max(10_000, steps), compile=args.compile)


def _learn_rounds(workers: dict[str, Worker], args: argparse.Namespace) -> dict[str, list[float]]:
    """Per round and side, the updates/s of learning ``args.steps`` env steps; sides alternate."""
    rates: dict[str, list[float]] = {name: [] for name in workers}
    for r in range(args.rounds):
        for name in round_order(list(workers), r):
            updates, seconds = workers[name](args.steps)
            if not updates:
                raise RuntimeError(f"{name} made no update in {args.steps} steps: raise --steps")
            rates[name].append(updates / seconds)
        print(f"round {r + 1}: " + ", ".join(f"{n} {rates[n][-1]:.2f} updates/s" for n in rates), flush=True)
    return rates


def learn_benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Updates/s of ``learn`` for ours (and the baseline), in alternating rounds; the result row."""
    options = dict(threads=args.threads or torch.get_num_threads(), device=args.device, env=LEARN_ENV,
                   model=learn_model(args))
    roots = {"ours": ROOT, **({"baseline": args.baseline} if args.baseline else {})}
    with contextlib.ExitStack() as stack:
        workers = {}
        for name, root in roots.items():
            workers[name] = stack.enter_context(Worker(root, LEARN_TASK, options))
            updates, seconds = workers[name](args.warmup_steps)
            print(f"{name} ({workers[name].sb3_dreamer}): warm-up learn of {args.warmup_steps} steps, {updates} "
                  f"updates{' (compile included)' if args.compile else ''}, in {seconds:.1f} s", flush=True)
        rates = _learn_rounds(workers, args)
    ours = statistics.median(rates["ours"])
    result = dict(env=LEARN_ENV, **{k: v for k, v in options["model"].items() if k != "buffer_size"},
                  device=args.device, threads=options["threads"], torch=torch.__version__, rounds=args.rounds,
                  steps_per_round=args.steps, ours_updates_per_s=round(ours, 2))
    line = f"learn on {LEARN_ENV} ({args.size}, {options['threads']} threads): ours {ours:.2f} updates/s"
    if args.baseline:
        baseline = statistics.median(rates["baseline"])
        ratios = [o / b for o, b in zip(rates["ours"], rates["baseline"])]
        result.update(baseline=str(args.baseline), baseline_revision=revision(args.baseline),
                      baseline_updates_per_s=round(baseline, 2),
                      ratio_ours_over_baseline=round(statistics.median(ratios), 3),
                      ratio_min=round(min(ratios), 3), ratio_max=round(max(ratios), 3))
        line += (f", baseline {baseline:.2f} updates/s, ours/baseline {result['ratio_ours_over_baseline']:.2f} "
                 f"(rounds {result['ratio_min']:.2f}-{result['ratio_max']:.2f})")
    print(line + "; load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    return result


def parse_learn_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--learn", action="store_true", required=True, help="time DreamerV3.learn")
    parser.add_argument("--baseline", default=None,
                        help="a checkout of another revision to time beside ours (git worktree add .dev/baseline REV)")
    parser.add_argument("--size", default=CPU.model["size"], help="model size (the cpu protocol's by default)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=CPU.model["compile"],
                        help="torch.compile the update's loops (the cpu protocol's default: on)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads on CPU")
    parser.add_argument("--warmup-steps", type=positive_int, default=200,
                        help="env steps learnt before timing (compile included; updates start after "
                             "one sequence, batch length + 1 steps)")
    parser.add_argument("--steps", type=positive_int, default=500, help="env steps learnt per round and side")
    parser.add_argument("--rounds", type=positive_int, default=3)
    args = parser.parse_args(argv)
    if args.baseline is not None:
        try:
            args.baseline = check_checkout(args.baseline)
        except ValueError as error:
            parser.error(str(error))
    return args


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="size1m")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch-size", type=positive_int, default=16)
    parser.add_argument("--batch-length", type=positive_int, default=64)
    parser.add_argument("--imag-last", type=non_negative_int, default=0, help="imagine from the last K states (0: all)")
    parser.add_argument("--obs-dim", type=positive_int, default=24)
    parser.add_argument("--image", type=non_negative_int, default=0,
                        help="observe an RGB image this many pixels a side (CnnPolicy) instead of --obs-dim numbers")
    parser.add_argument("--action-dim", type=positive_int, default=6)
    parser.add_argument("--updates", type=positive_int, default=50)
    parser.add_argument("--warmup", type=non_negative_int, default=5,
                        help="updates before timing (graph capture included)")
    parser.add_argument("--no-cuda-graph", action="store_true")
    parser.add_argument("--no-amp", action="store_true")
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                        help="torch.compile the update's loops (default: on CUDA only)")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads on CPU")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if "--env" in argv:
        from experiments.env_benchmark import main as env_main

        env_main(argv)
        return
    if "--learn" in argv:
        learn_benchmark(parse_learn_args(argv))
        return
    agent_benchmark(parse_args(argv))


if __name__ == "__main__":
    main()
