"""Render a task, nominal and degraded side by side, to a GIF (or MP4) through the envs' ``render()``.

    python examples/record_video.py --task OrbitalNavigation-v0                     # scripted controller
    python examples/record_video.py --task OrbitalNavigation-v0 \\
        --checkpoint examples/checkpoints/OrbitalNavigation-v0.zip                   # a DreamerV3 agent
    python examples/record_video.py --task Screwdriving-v0 --format gif mp4         # MP4 needs imageio-ffmpeg

Both robots start from the same seeded worlds with nominal physics (no randomisation) and act on
their own observations; world ``--world`` of ``--worlds`` is shown (a failure hurts some worlds more
than others). Every ``--stride``-th step is rendered (Newton's ray-traced camera, headless, on CPU
or GPU), shrunk to ``--width`` x ``--height`` and labelled with the failure and the current
``info["progress"]``. The GIF plays at ``--fps``, so one GIF second is ``stride * control_dt * fps``
seconds of simulation. Writes ``<out>.gif`` (default ``docs/videos/<task>``).
"""

from __future__ import annotations

import argparse
import pathlib
import warnings
from collections.abc import Iterable, Sequence
from typing import Protocol

import numpy as np
from PIL import Image, ImageDraw
from stable_baselines3.common.vec_env import VecEnv

from experiments.cli import non_negative_int, positive_float, positive_int
from experiments.task_baselines import TASKS, scripted_policy

LABEL_HEIGHT = 14


class Predictor(Protocol):
    """What SB3's ``evaluate_policy`` calls: a DreamerV3, any SB3 model or a scripted controller."""

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True): ...


def label(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with a black strip below it holding ``text``."""
    image = Image.new("RGB", (frame.shape[1], frame.shape[0] + LABEL_HEIGHT))
    image.paste(Image.fromarray(frame), (0, 0))
    ImageDraw.Draw(image).text((3, frame.shape[0] + 1), text, fill=(255, 255, 255))
    return np.asarray(image)


def steps_shown(total: int, enabled: bool, description: str) -> Iterable[int]:
    """``range(total)``, shown as a progress bar when ``enabled`` (SB3's ``progress_bar`` style:
    tqdm with rich, ``pip install tqdm rich``)."""
    if not enabled:
        return range(total)
    from tqdm import TqdmExperimentalWarning
    from tqdm.rich import tqdm

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TqdmExperimentalWarning)
        return tqdm(range(total), desc=description)


def record(envs: dict[str, VecEnv], policies: dict[str, Predictor], steps: int, stride: int,
           size: tuple[int, int] | None = None, progress_bar: bool = False) -> list[np.ndarray]:
    """Step every env with its policy for ``steps`` steps from a reset; every ``stride``-th step,
    one frame of all envs side by side, each resized to ``size`` (width, height) and labelled.

    Each env renders, and the label shows the progress of, its world ``render_world`` (0 when it has
    none); the policies act on all worlds of their own env, recurrently. ``progress_bar`` shows the
    steps done.
    """
    if set(envs) != set(policies):
        raise ValueError(f"envs {sorted(envs)} and policies {sorted(policies)} must have the same labels")
    if steps < 1 or stride < 1:
        raise ValueError(f"steps and stride must be >= 1, got {steps} and {stride}")
    obs = {name: env.reset() for name, env in envs.items()}
    states = dict.fromkeys(envs)
    starts = {name: np.ones(env.num_envs, dtype=bool) for name, env in envs.items()}
    progress = dict.fromkeys(envs, 0.0)
    frames = []
    for t in steps_shown(steps + 1, progress_bar, "recording"):
        if t % stride == 0:
            panels = []
            for name, env in envs.items():
                image = env.render()
                if not isinstance(image, np.ndarray) or image.ndim != 3:
                    raise ValueError(f"env {name!r} rendered {type(image).__name__}, not an RGB array: create it "
                                     "with render_mode='rgb_array'")
                if size is not None:
                    image = np.asarray(Image.fromarray(image).resize(size, Image.Resampling.LANCZOS))
                panels.append(label(image, f"{name}  progress {progress[name]:.2f}"))
            frames.append(np.concatenate(panels, axis=1))
        if t == steps:
            break
        for name, env in envs.items():
            actions, states[name] = policies[name].predict(obs[name], state=states[name], episode_start=starts[name],
                                                          deterministic=True)
            obs[name], _, starts[name], infos = env.step(actions)
            progress[name] = float(infos[getattr(env, "render_world", 0)].get("progress", np.nan))
    return frames


def write(frames: Sequence[np.ndarray], path: pathlib.Path, fps: float, colors: int = 32) -> pathlib.Path:
    """Write ``frames`` as a looping GIF (``.gif``, Pillow) or an MP4 (``.mp4``, imageio-ffmpeg).

    A GIF shares one palette of ``colors`` colours, taken from the first, middle and last frames,
    without dithering: textured ground then compresses to a few hundred KB.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        sample = Image.fromarray(np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=0))
        palette = sample.quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
        images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0,
                       optimize=True)
    elif path.suffix == ".mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401
        except ImportError as error:
            raise ImportError("MP4 output needs imageio and imageio-ffmpeg: "
                              "pip install imageio imageio-ffmpeg") from error
        pad = ((0, -frames[0].shape[0] % 16), (0, -frames[0].shape[1] % 16), (0, 0))  # codecs' macro blocks
        imageio.mimwrite(path, [np.pad(f, pad) for f in frames], fps=fps, macro_block_size=16)
    else:
        raise ValueError(f"unknown video format {path.suffix!r}; use .gif or .mp4")
    return path


def main(argv: Sequence[str] | None = None) -> list[pathlib.Path]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--checkpoint", type=pathlib.Path, help="a DreamerV3 zip (default: the scripted controller)")
    parser.add_argument("--seconds", type=positive_float, help="simulated time (default: one episode)")
    parser.add_argument("--stride", type=positive_int, default=5, help="render every N-th env step")
    parser.add_argument("--fps", type=positive_float, default=10.0, help="frames per second of the video")
    parser.add_argument("--colors", type=positive_int, default=32, help="GIF palette size")
    parser.add_argument("--width", type=positive_int, default=160)
    parser.add_argument("--height", type=positive_int, default=120)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--worlds", type=positive_int, default=1,
                        help="worlds per env (the failure hurts some more than others)")
    parser.add_argument("--world", type=non_negative_int, default=0, help="the world shown")
    parser.add_argument("--device", default="cpu", help="simulation device")
    parser.add_argument("--format", nargs="+", choices=("gif", "mp4"), default=["gif"])
    parser.add_argument("--out", type=pathlib.Path, help="default: docs/videos/<task>")
    parser.add_argument("--progress-bar", action="store_true", help="show a progress bar while recording")
    args = parser.parse_args(argv)

    from newton_tasks import make_vec_env
    from sb3_dreamer import DreamerV3

    spec = TASKS[args.task]
    # The scripted rover reads its steering angles; an agent sees the observations it was trained on.
    overrides = {} if args.checkpoint else dict(spec.get("overrides", {}))
    names = {"nominal": None, spec["degradation"]: spec["degradation"]}
    envs = {name: make_vec_env(args.task, num_envs=args.worlds, device=args.device, seed=args.seed, randomize=False,
                               degradation=degradation, render_mode="rgb_array", **overrides)
            for name, degradation in names.items()}
    for env in envs.values():
        env.render_world = args.world
    if args.checkpoint:
        model = DreamerV3.load(args.checkpoint, env=next(iter(envs.values())), device="cpu")
        policies = dict.fromkeys(envs, model)
    else:
        policies = {name: scripted_policy(args.task) for name in envs}
    env = next(iter(envs.values()))
    steps = env.task.config.episode_steps if args.seconds is None else round(args.seconds / env.control_dt)
    frames = record(envs, policies, steps, args.stride, (args.width, args.height), args.progress_bar)
    out = args.out or pathlib.Path("docs/videos") / args.task
    paths = [write(frames, out.with_suffix(f".{fmt}"), args.fps, args.colors) for fmt in args.format]
    speed = args.stride * env.control_dt * args.fps
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB, {len(frames)} frames, {speed:g}x real time)")
    return paths


if __name__ == "__main__":
    main()
