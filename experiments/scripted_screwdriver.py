"""A scripted screwdriver controller on ``Screwdriving-v0``: nominal arm vs ``tool_misalignment``.

The controller sees only the observations (the nominal TCP): it moves the TCP over the socket with
the tool pointing down, descends into the socket with a small preload and runs the bit once the
tip is inside. On the nominal arm this seats the bolt; with the tool bent by 15 deg at the flange the
real tip lands ~2 cm beside the socket and the bolt never turns.

Told the bend (``bend=`` the task's ``MountMisalignment``, the failure-aware reference), it places
the real tip instead: the tip sits at a fixed offset and rotation from the nominal TCP, so it
commands the nominal TCP that puts the real tip over the socket with the real tool axis down.

    python -m experiments.scripted_screwdriver --worlds 4 --seconds 6
    python -m experiments.scripted_screwdriver --seconds 15 --decimation 50 --action-scale 0.01 --action-noise 0.01
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

import numpy as np

from experiments.cli import non_negative_float, non_negative_int, positive_float, positive_int
from newton_tasks import get_task_class, make_vec_env
from newton_tasks.degradation import MountMisalignment
from newton_tasks.robots.arm import TOOL_LENGTH
from newton_tasks.screw_thread import ScrewSpec

SOCKET_DEPTH = 3.95e-3


def rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    """(N, 6) first two columns -> (N, 3, 3) rotation matrices."""
    c0, c1 = r6[:, 0:3], r6[:, 3:6]
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def matrix_to_rotvec(rot: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 3) rotation vectors."""
    cos = np.clip((np.trace(rot, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    axis = np.stack([rot[:, 2, 1] - rot[:, 1, 2], rot[:, 0, 2] - rot[:, 2, 0], rot[:, 1, 0] - rot[:, 0, 1]], axis=-1)
    sin = np.sin(angle)
    scale = np.where(sin > 1e-6, angle / (2.0 * np.maximum(sin, 1e-6)), 0.5)
    return axis * scale[:, None]


def rotvec_to_matrix(vec: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors -> (N, 3, 3) rotation matrices (Rodrigues)."""
    angle = np.linalg.norm(vec, axis=1)
    axis = vec / np.maximum(angle, 1e-12)[:, None]
    k = np.zeros((len(vec), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of ``v`` down to at most ``limit`` in norm."""
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, 1e-12))


EARLIER_SOCKET = ScrewSpec(lead_in=0.4e-3, tilt_clearance=math.radians(3.0), tilt_falloff=math.radians(2.0))
"""The task's socket up to version 0.2.0: a 0.5 mm mouth (0.4 mm chamfer) and full grip only within 3 deg."""


class ScriptedScrewdriver:
    """Hover over the socket, descend into it with a preload, and turn; vectorised over worlds.

    It integrates its own copy of the env's TCP command (the action is relative to it), starting
    from the TCP observed at reset.

    Args:
        action_scale: the env's metres / radians per unit action.
        hover: height above the socket's mouth while aligning [m].
        preload: how far below the socket floor the TCP is commanded, pressing the bit in [m].
        align_tolerance: horizontal error below which the descent starts [m]; inside the socket's
            2.1 mm lead-in, which centres the tip as it descends.
        abort_tolerance: horizontal error above which a descent is abandoned for a new alignment [m].
        max_step: largest command change per step, metres and radians; never more than one unit
            action (``action_scale``), so that the action sent is the step integrated here.
        bend: the tool's known mount misalignment (``None``: the nominal tool).
    """

    def __init__(self, action_scale: float = 0.1, hover: float = 0.01, preload: float = 0.002,
                 align_tolerance: float = 1.5e-3, abort_tolerance: float = 2.5e-3,
                 max_step: tuple[float, float] = (0.002, 0.03), bend: MountMisalignment | None = None):
        self.action_scale = action_scale
        self.hover = hover
        self.preload = preload
        self.align_tolerance = align_tolerance
        self.abort_tolerance = abort_tolerance
        self.max_step = (min(max_step[0], action_scale), min(max_step[1], action_scale))
        bent = np.eye(3) if bend is None else rotvec_to_matrix(
            np.radians(bend.angle_deg) * np.asarray(bend.axis, dtype=np.float64)[None] / np.linalg.norm(bend.axis))[0]
        tool = np.array([0.0, 0.0, TOOL_LENGTH])
        self.tip_offset = bent @ tool - tool  # the real tip in the nominal TCP frame, from the nominal TCP
        self.target_rot = np.diag([1.0, -1.0, -1.0]) @ bent.T  # the real tool z straight down, like the socket frame

    def reset(self, obs: dict[str, np.ndarray], worlds: np.ndarray | None = None) -> None:
        """Start from the TCP pose observed after a reset, in every world or in the ``worlds`` flagged."""
        proprio = obs["proprio"]
        if worlds is None:
            self.cmd_pos = proprio[:, 0:3].astype(np.float64).copy()
            self.cmd_rot = rot6d_to_matrix(proprio[:, 3:9].astype(np.float64))
            self.descending = np.zeros(len(proprio), dtype=bool)
            return
        rows = np.flatnonzero(worlds)
        self.cmd_pos[rows] = proprio[rows, 0:3]
        self.cmd_rot[rows] = rot6d_to_matrix(proprio[rows, 3:9].astype(np.float64))
        self.descending[rows] = False

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Actions (N, 7) for observations ``obs``."""
        tcp = obs["proprio"][:, 0:3].astype(np.float64)
        mouth = tcp + obs["state"][:, 0:3]
        tip = tcp + rot6d_to_matrix(obs["proprio"][:, 3:9].astype(np.float64)) @ self.tip_offset
        horizontal = np.linalg.norm(mouth[:, :2] - tip[:, :2], axis=1)
        limit = np.where(self.descending, self.abort_tolerance, self.align_tolerance)
        self.descending = horizontal < limit
        goal = mouth.copy()
        goal[:, 2] += np.where(self.descending, -SOCKET_DEPTH - self.preload, self.hover)
        goal -= self.cmd_rot @ self.tip_offset  # the nominal TCP that puts the real tip there
        d_pos = clip_norm(goal - self.cmd_pos, self.max_step[0])
        d_rot = clip_norm(matrix_to_rotvec(self.target_rot @ self.cmd_rot.transpose(0, 2, 1)), self.max_step[1])
        self.cmd_pos += d_pos
        self.cmd_rot = rotvec_to_matrix(d_rot) @ self.cmd_rot
        turn = self.descending & (tip[:, 2] < mouth[:, 2] - 1e-3)
        scale = np.array([self.action_scale] * 6 + [1.0])
        actions = np.concatenate([d_pos, d_rot, np.where(turn, -1.0, 1.0)[:, None]], axis=1) / scale
        return np.clip(actions, -1.0, 1.0).astype(np.float32)


def run(env, steps: int, action_noise: float = 0.0, seed: int = 0, bend: MountMisalignment | None = None,
        align_tolerance: float = 1.5e-3) -> np.ndarray:
    """Run the scripted controller (told the tool's ``bend``, if given) for ``steps`` env steps from a
    reset, with Gaussian noise of std ``action_noise`` on its actions (normalised units); the final
    progress per world. A descent is abandoned 1 mm beyond ``align_tolerance``, and never within 2 mm."""
    controller = ScriptedScrewdriver(action_scale=env.get_attr("action_scale")[0], bend=bend,
                                     align_tolerance=align_tolerance,
                                     abort_tolerance=max(2e-3, align_tolerance + 1e-3))
    rng = np.random.default_rng(seed)
    obs = env.reset()
    controller.reset(obs)
    progress = np.zeros(env.num_envs)
    for _ in range(steps):
        actions = controller(obs)
        if action_noise:
            actions = np.clip(actions + action_noise * rng.standard_normal(actions.shape), -1.0, 1.0)
        obs, _, _, infos = env.step(actions.astype(np.float32))
        progress = np.array([info["progress"] for info in infos])
    return progress


def main(argv: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=positive_int, default=4)
    parser.add_argument("--seconds", type=positive_float, default=6.0, help="simulated time per run")
    parser.add_argument("--device", default=None)
    parser.add_argument("--no-randomize", action="store_true", help="nominal physics instead of domain randomisation")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--decimation", type=positive_int,
                        help="physics steps per control step (default: the task's 10, 50 Hz)")
    parser.add_argument("--action-scale", type=positive_float,
                        help="metres and radians per unit action (default: the task's)")
    parser.add_argument("--action-noise", type=non_negative_float, default=0.0,
                        help="std of Gaussian noise on the actions")
    parser.add_argument("--earlier-socket", action="store_true",
                        help="the socket before the lead-in and the ball-end allowance (EARLIER_SOCKET)")
    parser.add_argument("--align-tolerance", type=positive_float, default=1.5,
                        help="horizontal error [mm] below which the controller descends")
    args = parser.parse_args(argv)
    options = {k: v for k, v in (("decimation", args.decimation), ("action_scale", args.action_scale)) if v is not None}
    if args.earlier_socket:
        options["screw"] = EARLIER_SOCKET
    results = {}
    bend = get_task_class("Screwdriving-v0").degradations["tool_misalignment"]
    for name, degradation, known in (("nominal", None, None), ("tool_misalignment", "tool_misalignment", None),
                                     ("told the bend", "tool_misalignment", bend)):
        env = make_vec_env("Screwdriving-v0", num_envs=args.worlds, device=args.device, degradation=degradation,
                           randomize=not args.no_randomize, seed=args.seed, **options)
        steps = round(args.seconds / env.control_dt)
        results[name] = run(env, steps, args.action_noise, args.seed, known, args.align_tolerance * 1e-3)
        env.close()
    print(f"scripted screwdriver, {args.worlds} worlds, {args.seconds:g} s, {options or 'task defaults'}, "
          f"action noise {args.action_noise:g}: final progress (1 = seated)")
    for name, progress in results.items():
        print(f"  {name:18s} mean {progress.mean():.3f}  min {progress.min():.3f}  max {progress.max():.3f}")
    return results


if __name__ == "__main__":
    main()
