"""Our DreamerV3 update beside today's code (``--baseline``) and NM512/r2dreamer's (``--peer``),
timed in the same run, interleaved.

``--baseline DIR`` is a checkout of an older revision of this repository (``git worktree add
.dev/baseline REV``): the same update, built by that revision's own ``build_ours``, runs in a
worker process on DIR's code (two versions of ``sb3_dreamer`` cannot share a process), so that a
speed-up is measured against the code it replaces. The peer's source (github.com/NM512/r2dreamer,
measured at commit 546e4fa) stays outside this repository and is imported unmodified from
``--peer PATH``; it needs ``omegaconf``, ``tensordict`` and PyYAML. Every run gets the same
widths, batch, observation and action sizes (39-D observations and 12 actions, as
``OrbitalNavigation-v0``), device and thread count. The order of the runs alternates by round, so
that a shared machine's load hits all alike; the figures to report are the medians over rounds of
the baseline's and the peer's time over ours. Each run's warm-up time is printed; with
``--compile --cold-compile`` every run compiles in a fresh, empty inductor cache, so those are cold
compile times::

    python -m experiments.benchmark_peer --baseline .dev/baseline --peer .dev/peer/r2dreamer_src --device cpu \\
        --threads 1 --compile --batch-size 8 --batch-length 32 --imag-last 8
    python -m experiments.benchmark_peer --baseline .dev/baseline --device cpu --threads 1 --compile --cold-compile
    python -m experiments.benchmark_peer --peer .dev/peer/r2dreamer_src --device cuda --compile

What each side times: ours is ``DreamerV3.train`` (replay sampling, the update, the latents
written back); the peer's is ``Dreamer.update`` on a pool of random batches already on the device
(its replay is stubbed out). Under ``--compile`` ours compiles the loops' step functions and the
imagination losses, the peer its whole gradient computation (``torch.compile(_cal_grad,
mode="reduce-overhead")``; on a CPU that takes minutes). On CUDA the peer runs its own fp16
autocast and ours bf16 autocast under a CUDA graph (``--no-cuda-graph`` to run ours eagerly); on
a CPU both run float32. The peer has no setting to imagine from fewer than all posterior states
(its replay value loss bootstraps from every one of them), so ``--imag-last`` applies to ours only.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import statistics
import sys
import tempfile
import time
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import torch

from experiments.benchmark import Worker, _fill_replay, _ShapeEnv, _sync, check_checkout, revision, round_order
from experiments.cli import non_negative_int, positive_int
from sb3_dreamer import DreamerV3
from sb3_dreamer.presets import SIZES, ModelSize

#: Files whose presence marks a NM512/r2dreamer source tree.
PEER_FILES = ("dreamer.py", "rssm.py", "tools.py", "configs/configs.yaml", "configs/model/_base_.yaml",
              "configs/model/size12M.yaml", "configs/env/dmc_proprio.yaml")

#: Files a ``--baseline`` checkout needs: the worker imports its ``build_ours`` from here.
BASELINE_FILES = ("sb3_dreamer/__init__.py", "experiments/benchmark_peer.py")

#: The arguments of ``build_ours`` besides the size, passed on to the baseline's.
BUILD_ARGS = ("imag_last", "batch_size", "batch_length", "no_cuda_graph", "compile", "device", "obs_dim",
              "action_dim")

#: The baseline worker's task (``experiments.benchmark.Worker``): the update built by the checkout's
#: own ``build_ours``, then per request N the seconds of each of N updates, timed as ``time_updates``.
BASELINE_TASK = """
import argparse
import time

import torch

from experiments import benchmark_peer

check_imported_from_root(benchmark_peer)
torch.set_num_threads(options["threads"])
torch.set_float32_matmul_precision("high")
torch.manual_seed(0)
update = benchmark_peer.build_ours(options["size"], argparse.Namespace(**options["args"]))
device = torch.device(options["args"]["device"])


def sync():
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def serve(count):
    times = []
    for _ in range(count):
        sync()
        start = time.perf_counter()
        update()
        sync()
        times.append(time.perf_counter() - start)
    return times
"""


def check_peer_source(path: str | os.PathLike) -> Path:
    """``path`` as an absolute path if it holds a r2dreamer source tree; ValueError otherwise."""
    root = Path(path).expanduser().resolve()
    if not root.is_dir():
        raise ValueError(f"--peer {path}: no such directory (expected a NM512/r2dreamer source tree)")
    missing = [name for name in PEER_FILES if not (root / name).is_file()]
    if missing:
        raise ValueError(f"--peer {path} is not a NM512/r2dreamer source tree: missing {', '.join(missing)}")
    return root


def _drop(config, *keys: str) -> None:
    """Remove ``keys`` where present, without resolving their interpolations."""
    for key in keys:
        if key in config:
            del config[key]


def _peer_config(root: Path, size: ModelSize, args: argparse.Namespace):
    """The peer's hydra config for vector observations, composed by hand (no hydra needed)."""
    from omegaconf import OmegaConf

    configs = root / "configs"
    top = OmegaConf.load(configs / "configs.yaml")
    _drop(top, "defaults", "hydra", "logdir")  # hydra-only keys; logdir needs hydra's ${now:}
    env = OmegaConf.load(configs / "env" / "dmc_proprio.yaml")  # mlp_keys '.*', no CNN
    _drop(env, "defaults")
    model = OmegaConf.load(configs / "model" / "size12M.yaml")
    _drop(model, "defaults")
    model = OmegaConf.merge(OmegaConf.load(configs / "model" / "_base_.yaml"), model,
                            dict(deter=size.deter, hidden=size.hidden, discrete=size.classes, units=size.units))
    cfg = OmegaConf.merge(OmegaConf.create({"env": env, "model": model}), top)  # hydra's order
    cfg.device = args.device
    cfg.batch_size = args.batch_size
    cfg.batch_length = args.batch_length
    cfg.model.compile = bool(args.compile)
    cfg.model.rep_loss = "dreamer"  # DreamerV3's decoder reconstruction, as ours (the peer's default is Barlow)
    cfg.model.imag_horizon = 15
    OmegaConf.resolve(cfg)
    return cfg


class _PeerReplay:
    """Stands in for the peer's ``buffer.Buffer``: a pool of random batches on the device."""

    def __init__(self, agent, args: argparse.Namespace, device: torch.device, pool: int = 4) -> None:
        from tensordict import TensorDict

        B, T = args.batch_size, args.batch_length
        gen = torch.Generator().manual_seed(1)
        is_first = torch.zeros(B, T, 1, dtype=torch.bool)
        is_first[:, 0] = True
        self.pool = [
            TensorDict(
                {
                    "state": torch.randn(B, T, args.obs_dim, generator=gen),
                    "action": torch.rand(B, T, args.action_dim, generator=gen) * 2 - 1,
                    "reward": torch.randn(B, T, 1, generator=gen),
                    "is_first": is_first,
                    "is_last": torch.zeros(B, T, 1, dtype=torch.bool),
                    "is_terminal": torch.zeros(B, T, 1, dtype=torch.bool),
                },
                batch_size=(B, T),
            ).to(device)
            for _ in range(pool)
        ]
        initial = agent.get_initial_state(B)
        self.initial = (initial["stoch"].clone(), initial["deter"].clone())
        self.calls = 0

    def sample(self):
        self.calls += 1
        return self.pool[self.calls % len(self.pool)], None, self.initial

    def update(self, index, stoch, deter) -> None:
        """The peer writes latents back into its replay here; the pool keeps none."""


def build_peer(root: Path, size: ModelSize, args: argparse.Namespace) -> Callable[[], None]:
    """One update of the peer's agent, as a callable; imports the peer from ``root``."""
    sys.path.insert(0, str(root))
    try:
        import torch.utils.tensorboard
    except ImportError:
        sys.modules["torch.utils.tensorboard"] = types.SimpleNamespace(SummaryWriter=None)
    import dreamer as peer_dreamer
    import tools as peer_tools

    device = torch.device(args.device)
    if device.type != "cuda":
        # The peer wraps its gradient computation in fp16 autocast; float32 on a CPU, as ours.
        autocast = torch.amp.autocast
        peer_dreamer.autocast = lambda device_type, dtype=None, **kw: autocast(device_type, dtype=dtype, enabled=False)
    cfg = _peer_config(root, size, args)
    peer_tools.set_seed_everywhere(0)
    obs_space = types.SimpleNamespace(spaces={"state": types.SimpleNamespace(shape=(args.obs_dim,))})
    act_space = types.SimpleNamespace(shape=(args.action_dim,))  # a Box: the bounded-normal actor
    with contextlib.redirect_stdout(io.StringIO()):  # the peer prints its parameter counts
        agent = peer_dreamer.Dreamer(cfg.model, obs_space, act_space).to(device)
    replay = _PeerReplay(agent, args, device)
    return lambda: agent.update(replay)


def build_ours(size_name: str, args: argparse.Namespace) -> Callable[[], None]:
    """One update of ours (``DreamerV3.train(1)``), as a callable."""
    config = {"imag_last": args.imag_last} if args.imag_last else None
    model = DreamerV3("MlpPolicy", _ShapeEnv(args.obs_dim, args.action_dim), size=size_name,
                      batch_size=args.batch_size, batch_length=args.batch_length,
                      buffer_size=max(10_000, 4 * args.batch_length), config=config,
                      cuda_graph=False if args.no_cuda_graph else None, compile=args.compile,
                      device=args.device, seed=0)
    _fill_replay(model, max(1_000, 4 * args.batch_length))
    return lambda: model.train(1)


def time_updates(update: Callable[[], None], count: int, device: torch.device) -> list[float]:
    """Seconds of each of ``count`` updates."""
    times = []
    for _ in range(count):
        _sync(device)
        start = time.perf_counter()
        update()
        _sync(device)
        times.append(time.perf_counter() - start)
    return times


def interleaved(runs: dict[str, Callable[[int], list[float]]], rounds: int, updates: int) -> dict[str, list[float]]:
    """Per round and run, the median seconds of ``updates`` updates; the order alternates by round.

    Each run times ``count`` updates when called with ``count`` (``time_updates`` for the
    in-process ones, a request for the baseline's worker)."""
    medians: dict[str, list[float]] = {name: [] for name in runs}
    for r in range(rounds):
        for name in round_order(list(runs), r):
            medians[name].append(statistics.median(runs[name](updates)))
        print(f"round {r + 1}: " + ", ".join(f"{n} {medians[n][-1] * 1e3:.1f} ms" for n in runs), flush=True)
    return medians


@contextlib.contextmanager
def compile_cache(directory: str | None) -> Iterator[None]:
    """Inside, torch inductor's on-disk caches (Triton's too) are in ``directory`` and its in-memory
    ones start empty, so what compiles there compiles from scratch; a worker started inside
    inherits the directory. The variables are restored on the way out. None: no change."""
    if directory is None:
        yield
        return
    from torch._inductor.utils import clear_caches

    names = ("TORCHINDUCTOR_CACHE_DIR", "TRITON_CACHE_DIR")
    saved = {name: os.environ.get(name) for name in names}
    os.environ.update(TORCHINDUCTOR_CACHE_DIR=directory, TRITON_CACHE_DIR=os.path.join(directory, "triton"))
    clear_caches()
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _baseline_options(args: argparse.Namespace) -> dict[str, Any]:
    """What the baseline's worker builds: the same size and ``build_ours`` arguments as ours."""
    return dict(size=args.size, threads=torch.get_num_threads(), args={k: getattr(args, k) for k in BUILD_ARGS})


def _start(name: str, args: argparse.Namespace, device: torch.device,
           stack: contextlib.ExitStack) -> Callable[[int], list[float]]:
    """Run ``name`` (ours, baseline or peer), built: a callable timing that many updates."""
    if name == "baseline":
        return stack.enter_context(Worker(args.baseline, BASELINE_TASK, _baseline_options(args)))
    update = build_ours(args.size, args) if name == "ours" else build_peer(args.peer, SIZES[args.size], args)
    return lambda count: time_updates(update, count, device)


def start_runs(args: argparse.Namespace, device: torch.device, warmup: int,
               stack: contextlib.ExitStack) -> tuple[dict[str, Callable[[int], list[float]]], dict[str, float]]:
    """The runs (ours, then the baseline and the peer where given), each built and warmed up in
    turn (under ``--cold-compile`` in a fresh cache of its own); the seconds of each warm-up."""
    names = ["ours", *(["baseline"] if args.baseline else []), *(["peer"] if args.peer else [])]
    runs, warmup_s = {}, {}
    for name in names:
        cache = stack.enter_context(tempfile.TemporaryDirectory(prefix=f"inductor-{name}-")) if args.cold_compile \
            else None
        with compile_cache(cache):
            runs[name] = _start(name, args, device, stack)
            start = time.perf_counter()
            runs[name](warmup)
            warmup_s[name] = time.perf_counter() - start
        where = f" ({runs[name].sb3_dreamer})" if name == "baseline" else ""
        compiled = " (cold compile included)" if args.cold_compile else " (compile included)" if args.compile else ""
        print(f"{name}{where}: {warmup} warm-up updates{compiled} in {warmup_s[name]:.1f} s", flush=True)
    return runs, warmup_s


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", default=None,
                        help="a checkout of another revision to time beside ours (git worktree add .dev/baseline REV)")
    parser.add_argument("--peer", default=None, help="a NM512/r2dreamer source tree (never committed here)")
    parser.add_argument("--size", default="size1m", choices=list(SIZES), help="model size (debug: not with --peer)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch-size", type=positive_int, default=16)
    parser.add_argument("--batch-length", type=positive_int, default=64)
    parser.add_argument("--imag-last", type=non_negative_int, default=0,
                        help="ours imagines from the last K states (0: all)")
    parser.add_argument("--obs-dim", type=positive_int, default=39)
    parser.add_argument("--action-dim", type=positive_int, default=12)
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=False,
                        help="torch.compile every update (the peer's whole gradient step: minutes on a CPU)")
    parser.add_argument("--cold-compile", action="store_true",
                        help="compile each run in a fresh, empty inductor cache (warm-ups: cold compile times)")
    parser.add_argument("--no-cuda-graph", action="store_true", help="ours without its CUDA graph")
    parser.add_argument("--threads", type=positive_int, default=None, help="torch intra-op threads (CPU)")
    parser.add_argument("--warmup", type=non_negative_int, default=None,
                        help="updates of each before timing (cpu 2, cuda 10)")
    parser.add_argument("--rounds", type=positive_int, default=5)
    parser.add_argument("--updates", type=positive_int, default=None,
                        help="timed updates per round and agent (cpu 3, cuda 20)")
    parser.add_argument("--json", default=None, help="append the result as one JSON line to this file")
    args = parser.parse_args(argv)
    if args.peer is None and args.baseline is None:
        parser.error("nothing to time ours against: give --peer PATH, --baseline DIR or both")
    if args.cold_compile and not args.compile:
        parser.error("--cold-compile times cold compiles: it needs --compile")
    if args.peer is not None and args.size == "debug":
        parser.error("--size debug has no r2dreamer counterpart: use it with --baseline only")
    try:
        if args.peer is not None:
            args.peer = check_peer_source(args.peer)
        if args.baseline is not None:
            args.baseline = check_checkout(args.baseline, BASELINE_FILES)
    except ValueError as error:
        parser.error(str(error))
    return args


def _ratios(medians: dict[str, list[float]], name: str) -> list[float]:
    """Per round, run ``name``'s time over ours."""
    return [other / ours for ours, other in zip(medians["ours"], medians[name])]


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.set_float32_matmul_precision("high")  # as the peer's train.py; for every run alike
    warmup = args.warmup if args.warmup is not None else (10 if cuda else 2)
    updates = args.updates if args.updates is not None else (20 if cuda else 3)
    torch.manual_seed(0)
    with contextlib.ExitStack() as stack:
        runs, warmup_s = start_runs(args, device, warmup, stack)
        medians = interleaved(runs, args.rounds, updates)
    ms = {name: statistics.median(values) * 1e3 for name, values in medians.items()}
    hardware = torch.cuda.get_device_name(device) if cuda else f"{platform.processor() or platform.machine()}"
    result = dict(size=args.size, batch=f"{args.batch_size}x{args.batch_length}", imag_last=args.imag_last,
                  device=str(device), hardware=hardware, threads=torch.get_num_threads(), compile=args.compile,
                  cold_compile=args.cold_compile, torch=torch.__version__, rounds=args.rounds,
                  updates_per_round=updates, warmup_updates=warmup,
                  warmup_s={name: round(seconds, 1) for name, seconds in warmup_s.items()},
                  ours_ms=round(ms["ours"], 1))
    summary = [f"ours {ms['ours']:.1f} ms"]
    if args.baseline:
        ratios = _ratios(medians, "baseline")
        result.update(baseline=str(args.baseline), baseline_revision=revision(args.baseline),
                      baseline_ms=round(ms["baseline"], 1),
                      ratio_baseline_over_ours=round(statistics.median(ratios), 3),
                      ratio_baseline_min=round(min(ratios), 3), ratio_baseline_max=round(max(ratios), 3))
        summary.append(f"baseline ({result['baseline_revision'] or 'no git'}) {ms['baseline']:.1f} ms, "
                       f"baseline/ours {result['ratio_baseline_over_ours']:.2f} "
                       f"(rounds {result['ratio_baseline_min']:.2f}-{result['ratio_baseline_max']:.2f})")
    if args.peer:
        ratios = _ratios(medians, "peer")
        result.update(peer_ms=round(ms["peer"], 1), ratio_peer_over_ours=round(statistics.median(ratios), 3),
                      ratio_min=round(min(ratios), 3), ratio_max=round(max(ratios), 3))
        summary.append(f"peer {ms['peer']:.1f} ms, peer/ours {result['ratio_peer_over_ours']:.2f} "
                       f"(rounds {result['ratio_min']:.2f}-{result['ratio_max']:.2f})")
    result["load_average"] = list(os.getloadavg())
    print(f"{args.size} {result['batch']} imag_last={args.imag_last or 'all'} on {hardware} "
          f"({result['threads']} threads), {'compiled' if args.compile else 'eager'}: " + ", ".join(summary)
          + "; load average " + " ".join(f"{x:.2f}" for x in result["load_average"]))
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps(result) + "\n")
    return result


if __name__ == "__main__":
    main()
