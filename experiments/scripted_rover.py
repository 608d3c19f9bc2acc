"""A scripted rover controller on ``PlanetaryTraversal-v0``: nominal rover vs ``wheel_failure``.

The controller sees only the observations (with ``proprio="joints"``, for the steering angles): a
constant drive of 62% of the wheel-speed cap on every wheel (0.165 m/s, just above the 0.15 m/s
target), and four-wheel steering proportional to the heading error and the lateral distance to the
line. On the nominal rover it tracks the line across the obstacle course; with the front-right wheel
seized (steer and drive locked) it drags that wheel, slows down and veers, so its progress drops.
Told the failure (``lift_seized_wheel=True``, the failure-aware reference), it rolls the front axle
against its 15 deg limit, which lifts the front-right wheel off the ground, and drives on the other
three at full speed. Progress is the episode's final value, as ``sb3_dreamer.evaluation`` scores it.

    python -m experiments.scripted_rover --worlds 16 --seconds 120
    python -m experiments.scripted_rover --lift-seized-wheel --drive 1.0
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from experiments.cli import non_negative_int, positive_float, positive_int, task_option
from newton_tasks import NewtonVecEnv, make_vec_env

STEER_ACTION_SCALE = 0.7854
"""Radians of steer-target change per unit action (TASKS.md)."""
SUSPENSION_ACTION_SCALE = np.array([0.5236, 0.5236, 0.2618, 0.2618])
"""Radians of target change per unit action of suspension yaw (front, rear) and roll (front, rear)."""
STEER = slice(4, 8)
SUSPENSION = slice(8, 12)
ROLL_FRONT = 10
"""Action (and joint) index of the front suspension roll."""
LIFT_ROLL = -0.25
"""Front roll [rad] that lifts the front-right wheel clear (the joint's limit is 0.2618 rad); +0.25
lifts the front-left one instead."""
STEER_SIGN = np.array([1.0, 1.0, -1.0, -1.0])
"""Front wheels steer into the turn, rear wheels against it (four-wheel steering)."""


class ScriptedRover:
    """Proportional line tracking from observations, vectorised over worlds; the suspension is held
    at neutral (its targets are relative, so a zero action would let it creep under load).

    Args:
        heading_gain: steer angle per radian of heading error.
        lateral_gain: steer angle per metre of lateral distance.
        max_steer: largest steer angle commanded, radians.
        drive: wheel action (1 = 90 deg/s, 0.267 m/s on 0.17 m wheels).
        lift_seized_wheel: hold the front roll at ``LIFT_ROLL``, so a seized front-right wheel hangs
            in the air instead of dragging (the failure-aware reference).
    """

    def __init__(self, heading_gain: float = 1.0, lateral_gain: float = 1.5, max_steer: float = 0.5,
                 drive: float = 0.62, lift_seized_wheel: bool = False):
        self.heading_gain = heading_gain
        self.lateral_gain = lateral_gain
        self.max_steer = max_steer
        self.drive = drive
        self.suspension_target = np.zeros(4)
        if lift_seized_wheel:
            self.suspension_target[ROLL_FRONT - SUSPENSION.start] = LIFT_ROLL

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state, proprio = obs["state"], obs["proprio"]
        lateral = 2.0 * state[:, 0]  # left of the line positive
        # robot -> target rotation: its first column is the line direction in the body frame
        heading_error = np.arctan2(state[:, 2], state[:, 1])  # positive: the line points to the left
        steer = self.heading_gain * heading_error - self.lateral_gain * lateral
        steer = np.clip(steer, -self.max_steer, self.max_steer)
        steer_q = proprio[:, 6 + STEER.start:6 + STEER.stop]
        actions = np.zeros((len(state), 12), dtype=np.float32)
        actions[:, 0:4] = self.drive
        actions[:, STEER] = np.clip((steer[:, None] * STEER_SIGN - steer_q) / STEER_ACTION_SCALE, -1.0, 1.0)
        suspension_q = proprio[:, 6 + SUSPENSION.start:6 + SUSPENSION.stop]
        actions[:, SUSPENSION] = np.clip((self.suspension_target - suspension_q) / SUSPENSION_ACTION_SCALE, -1.0, 1.0)
        return actions


def speed_along_line(env: NewtonVecEnv, elapsed: float) -> np.ndarray:
    """Each world's mean speed [m/s] along its line since its reset ``elapsed`` seconds ago."""
    task = env.task
    position = task.sim.state.body_q.numpy()[task.root_bodies.numpy(), :3]
    return ((position - task.start.numpy()) * task.heading.numpy()).sum(axis=1) / elapsed


def run_episode(env: NewtonVecEnv, controller: ScriptedRover, steps: int) -> tuple[float, np.ndarray]:
    """Run ``steps`` env steps from a reset (at most one episode); returns the mean and each world's
    progress after the last step (the episode's score when ``steps`` is the episode length)."""
    obs = env.reset()
    for _ in range(steps):
        obs, _, _, infos = env.step(controller(obs))
    per_world = np.array([info["progress"] for info in infos])
    return float(per_world.mean()), per_world


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--seconds", type=positive_float, default=120.0, help="episode length to run")
    parser.add_argument("--device", default=None)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--no-randomize", action="store_true", help="nominal physics (no domain randomisation)")
    parser.add_argument("--drive", type=positive_float, default=0.62, help="wheel action (1: the rover's top speed)")
    parser.add_argument("--lift-seized-wheel", action="store_true",
                        help="roll the front axle to lift the front-right wheel (the failure-aware reference)")
    parser.add_argument("--option", type=task_option, action="append", default=[], metavar="KEY=VALUE",
                        help="override a task option (repeatable), e.g. decimation=8")
    args = parser.parse_args(argv)

    controller = ScriptedRover(drive=args.drive, lift_seized_wheel=args.lift_seized_wheel)
    results = {}
    for degradation in (None, "wheel_failure"):
        options = {"proprio": "joints", **dict(args.option)}
        probe = make_vec_env("PlanetaryTraversal-v0", num_envs=1, device="cpu", **options)
        steps = round(args.seconds / probe.control_dt)
        probe.close()
        env = make_vec_env("PlanetaryTraversal-v0", num_envs=args.worlds, device=args.device, seed=args.seed,
                           degradation=degradation, randomize=not args.no_randomize, episode_steps=steps + 1,
                           **options)
        mean, per_world = run_episode(env, controller, steps)
        speed = speed_along_line(env, steps * env.control_dt)
        env.close()
        name = degradation or "nominal"
        results[name] = mean
        print(f"{name:14s} progress {mean:.3f}  (worlds: min {per_world.min():.3f}, max {per_world.max():.3f}; "
              f"{args.worlds} worlds x {args.seconds:.0f} s)  speed along the line {speed.mean():.3f} m/s")
    return results


if __name__ == "__main__":
    main()
