"""A scripted spacecraft controller on ``OrbitalNavigation-v0``: nominal thrusters vs ``thruster_failure``.

The controller sees only the ``state`` observation: a PD law on the body-frame target position and
velocity, commanded through the thruster pairs that push along one body axis without torque (e.g.
thrusters 6 and 9 for +x), and a PD law turning the body toward the target's orientation, commanded
through the pairs that give a pure torque about one axis (e.g. 1 and 4 for +x). With thrusters 0-2
failed, five of these pairs have lost a thruster: the survivor gives a force with a torque (or a
torque with a force), the two loops fight, and the craft falls behind the target.

Told which thrusters failed (``failed=(0, 1, 2)``, the failure-aware reference), it asks the
working thrusters for the wrench the pairs would have given: the commands in [0, 1] whose body
wrench is nearest it in least squares.

    python -m experiments.scripted_spacecraft --worlds 16
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from experiments.cli import non_negative_int, positive_int
from newton_tasks import make_vec_env
from newton_tasks.robots import spacecraft

V_BODY = slice(18, 21)
"""``state`` layout: previous action (12), rot6d (6), body-frame linear velocity (3), ..."""
W_BODY = slice(21, 24)
"""... angular velocity (3), ..."""
TARGET_BODY = slice(24, 27)
"""... body-frame target position (3), ..."""
TARGET_ROT6D = slice(27, 33)
"""... and rot6d of the body->target rotation (6)."""
FORCE_PAIRS = {(0, 1): (6, 9), (0, -1): (0, 3), (1, 1): (4, 10), (1, -1): (1, 7), (2, 1): (5, 8), (2, -1): (2, 11)}
"""(body axis, direction) -> the two thrusters whose forces add along it and whose torques cancel."""
TORQUE_PAIRS = {(0, 1): ((1, 4), (8, 11)), (0, -1): ((2, 5), (7, 10)), (1, 1): ((2, 8), (3, 9)),
                (1, -1): ((0, 6), (5, 11)), (2, 1): ((0, 9), (4, 7)), (2, -1): ((1, 10), (3, 6))}
"""(body axis, direction) -> thruster pairs whose forces cancel and whose torques add about it."""
THRUSTER_WRENCHES = np.concatenate([-spacecraft.THRUSTER_EXHAUSTS,
                                    np.cross(spacecraft.THRUSTER_POSITIONS, -spacecraft.THRUSTER_EXHAUSTS)], axis=1).T
"""(6, 12) body-frame force [N] and torque [N m] about the cube's centre per unit command, in thrust units."""
ALLOCATION_ITERATIONS = 200


def allocate(wrench: np.ndarray, working: np.ndarray) -> np.ndarray:
    """Commands in [0, 1] (N, 12), zero on failed thrusters, whose wrench is nearest ``wrench`` (N, 6) in
    least squares: projected gradient descent, vectorised over worlds (the problem is 6 x 12 and convex)."""
    matrix = THRUSTER_WRENCHES * working[None, :]
    step = 1.0 / np.linalg.norm(matrix, 2) ** 2
    commands = np.zeros((len(wrench), matrix.shape[1]))
    for _ in range(ALLOCATION_ITERATIONS):
        commands = np.clip(commands - step * (commands @ matrix.T - wrench) @ matrix, 0.0, 1.0) * working
    return commands


def rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    """(N, 6) first two columns -> (N, 3, 3) rotation matrices."""
    c0, c1 = r6[:, 0:3], r6[:, 3:6]
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def matrix_to_rotvec(rot: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 3) rotation vectors."""
    angle = np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.stack([rot[:, 2, 1] - rot[:, 1, 2], rot[:, 0, 2] - rot[:, 2, 0], rot[:, 1, 0] - rot[:, 0, 1]], axis=-1)
    sin = np.sin(angle)
    return axis * np.where(sin > 1e-6, angle / (2.0 * np.maximum(sin, 1e-6)), 0.5)[:, None]


class ScriptedSpacecraft:
    """PD translation and attitude control through pure-force and pure-torque thruster pairs, vectorised
    over worlds; a thruster shared by both loops takes the larger command.

    Args:
        kp: thrust command per metre of body-frame target offset.
        kd: thrust command per m/s of body-frame velocity.
        k_attitude: torque command per radian of rotation to the target's orientation.
        k_rate: torque command per rad/s of body angular velocity.
        failed: thrusters known to have failed; the pairs' wrench is then re-allocated to the others.

    The default gains were chosen on the 16 worlds of seed 0 of the task's defaults (pose tracking,
    ``target_step=(0.02, 0.08)``) and score 0.89-0.90 on those of seeds 1 and 2
    (``docs/tasks/orbital_navigation.md``).
    """

    def __init__(self, kp: float = 8.0, kd: float = 4.0, k_attitude: float = 3.0, k_rate: float = 1.0,
                 failed: Sequence[int] = ()):
        self.kp = kp
        self.kd = kd
        self.k_attitude = k_attitude
        self.k_rate = k_rate
        if not set(failed) <= set(range(spacecraft.NUM_THRUSTERS)):
            raise ValueError(f"failed thrusters must be in 0-{spacecraft.NUM_THRUSTERS - 1}, got {tuple(failed)}")
        self.working = np.ones(spacecraft.NUM_THRUSTERS)
        self.working[list(failed)] = 0.0

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state = obs["state"].astype(np.float64)
        force = self.kp * state[:, TARGET_BODY] - self.kd * state[:, V_BODY]
        torque = (self.k_attitude * matrix_to_rotvec(rot6d_to_matrix(state[:, TARGET_ROT6D]))
                  - self.k_rate * state[:, W_BODY])
        commands = np.zeros((state.shape[0], 12))
        for (axis, sign), pair in FORCE_PAIRS.items():
            commands[:, pair] = np.maximum(commands[:, pair], np.clip(sign * force[:, axis], 0.0, 1.0)[:, None])
        for (axis, sign), pairs in TORQUE_PAIRS.items():
            for pair in pairs:
                commands[:, pair] = np.maximum(commands[:, pair],
                                               np.clip(sign * torque[:, axis], 0.0, 1.0)[:, None])
        if not self.working.all():
            commands = allocate(commands @ THRUSTER_WRENCHES.T, self.working)
        return np.where(commands > 0.0, commands, -1.0).astype(np.float32)


def run_episode(env, controller: ScriptedSpacecraft) -> np.ndarray:
    """One full episode from a reset; each world's episode progress (the mean of its per-step progress)."""
    obs = env.reset()
    while True:
        obs, _, dones, infos = env.step(controller(obs))
        if dones.all():
            return np.array([info["episode"]["progress"] for info in infos])


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=positive_int, default=16)
    parser.add_argument("--device", default=None)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    args = parser.parse_args(argv)
    results = {}
    for degradation in (None, "thruster_failure"):
        env = make_vec_env("OrbitalNavigation-v0", num_envs=args.worlds, device=args.device, seed=args.seed,
                           degradation=degradation)
        per_world = run_episode(env, ScriptedSpacecraft())
        env.close()
        name = degradation or "nominal"
        results[name] = float(per_world.mean())
        print(f"{name:16s} progress {per_world.mean():.3f}  (worlds: min {per_world.min():.3f}, "
              f"max {per_world.max():.3f}; {args.worlds} worlds x 30 s)")
    return results


if __name__ == "__main__":
    main()
