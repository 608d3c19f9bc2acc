"""How close a screwdriving agent's actor is to the scripted screwdriver it is shown, and how near
the socket its own actions bring the tool.

    python -m experiments.diagnose_screwdriving examples/checkpoints/Screwdriving-v0.zip

Two runs on the same ``--worlds`` randomised worlds (seed 12345, the evaluation worlds of
``pretrain.py``), in the examples' envs (``experiments/tasks.make_env``):

- *teacher-forced*: the scripted screwdriver acts; the agent's posterior follows the observations
  and the scripted actions, and its deterministic action is compared with the scripted one at
  every step (mean absolute gap per action dimension, beside the mean scripted action);
- *closed loop*: the agent acts (deterministic policy); the printed distance is the nominal TCP's
  to the socket mouth at a few times of the episode, with the final progress, and per world where
  the tool ended: its horizontal offset from the socket's axis, how deep the TCP is below the mouth
  (about 0.2-0.5 mm: pressing on the head's top face) and the tool's tilt from the bolt's axis.

``--earlier-socket`` runs both on the socket of version 0.2.0 (``scripted_screwdriver.EARLIER_SOCKET``).
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv

from experiments.cli import positive_int
from experiments.scripted_screwdriver import EARLIER_SOCKET, rot6d_to_matrix
from experiments.task_baselines import demonstrator
from experiments.tasks import TASK_OPTIONS, in_task_units, make_env, observation_scaler
from sb3_dreamer import DreamerV3

TASK = "Screwdriving-v0"
EVAL_SEED = 12345


def socket_distance(env: VecEnv, obs: dict[str, np.ndarray]) -> np.ndarray:
    """Distance [m] from the nominal TCP to the socket, from ``env``'s (scaled) observation."""
    return np.linalg.norm(observation_scaler(env).unscale(obs)["state"][:, 0:3], axis=1)


def teacher_forced_gap(model: DreamerV3, worlds: int, **options) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean |agent - scripted| and mean |scripted| per action dimension, and the scripted
    controller's final progress per world, over one episode with the scripted controller acting
    (``options`` over the examples' task options)."""
    env = make_env(TASK, broken=False, num_envs=worlds, seed=EVAL_SEED, **options)
    policy = model.policy
    act = in_task_units(demonstrator(TASK, TASK_OPTIONS[TASK]), env)
    obs, starts = env.reset(), np.ones(worlds, dtype=bool)
    latent = policy.world_model.rssm.initial(worlds, model.device)
    previous = torch.zeros(worlds, policy.action_dim, device=model.device)
    gaps, sizes = [], []
    for _ in range(env.get_attr("episode_steps")[0] - 1):
        shown = act(obs, starts)
        action = torch.as_tensor(policy.from_env_action(shown), device=model.device)
        with torch.no_grad():
            latent = policy.observe(policy.obs_as_tensors(obs), latent, previous, torch.as_tensor(starts))
            agent = policy.behavior.actor.sample(latent.features(), deterministic=True)
        gaps.append((agent - action).abs().cpu().numpy())
        sizes.append(action.abs().cpu().numpy())
        previous = action
        obs, _, starts, infos = env.step(shown)
    env.close()
    progress = np.array([info["progress"] for info in infos])
    return np.concatenate(gaps).mean(0), np.concatenate(sizes).mean(0), progress


def tool_placement(env: VecEnv, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per world, from ``env``'s (scaled) observation: the nominal TCP's horizontal offset [m] from
    the socket's axis, its depth [m] below the mouth, and the tool's tilt [deg] from the bolt's axis."""
    state = observation_scaler(env).unscale(obs)["state"].astype(np.float64)
    to_socket = rot6d_to_matrix(state[:, 3:9])
    return {"offset": np.linalg.norm(state[:, 0:2], axis=1), "depth": state[:, 2],
            "tilt": np.degrees(np.arccos(np.clip(np.abs(to_socket[:, 2, 2]), 0.0, 1.0)))}


def closed_loop(model: DreamerV3, worlds: int, times: tuple[int, ...],
                **options) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Mean TCP-socket distance [m] at each step in ``times``, final progress per world and the final
    ``tool_placement``, the agent acting (``options`` over the examples' task options)."""
    env = make_env(TASK, broken=False, num_envs=worlds, seed=EVAL_SEED, **options)
    obs, state, starts = env.reset(), None, np.ones(worlds, dtype=bool)
    distances = []
    for _ in range(env.get_attr("episode_steps")[0] - 1):
        action, state = model.predict(obs, state, starts, deterministic=True)
        obs, _, starts, infos = env.step(action)
        distances.append(socket_distance(env, obs).mean())
    placement = tool_placement(env, obs)
    env.close()
    return np.array(distances)[list(times)], np.array([info["progress"] for info in infos]), placement


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=pathlib.Path, help="a Screwdriving-v0 agent trained in the examples' envs")
    parser.add_argument("--worlds", type=positive_int, default=4)
    parser.add_argument("--earlier-socket", action="store_true", help="the socket of version 0.2.0")
    args = parser.parse_args(argv)
    options = {"screw": EARLIER_SOCKET} if args.earlier_socket else {}
    model = DreamerV3.load(args.checkpoint, device="cpu")
    gap, size, scripted = teacher_forced_gap(model, args.worlds, **options)
    np.set_printoptions(precision=4, suppress=True)
    print(f"teacher-forced, {args.worlds} worlds: mean |agent - scripted| per action {gap}")
    print(f"                          mean |scripted| per action {size}  "
          f"(scripted final progress {scripted.mean():.3f})")
    times = (0, 10, 30, 60, 100, 148)
    distance, progress, placement = closed_loop(model, args.worlds, times, **options)
    at = ", ".join(f"{t}: {d * 1000:.1f}" for t, d in zip(times, distance))
    print(f"closed loop: TCP-socket distance [mm] at steps {at}; final progress {progress.mean():.3f}")
    print("world  progress  offset [mm]  depth [mm]  tilt [deg]")
    for w in range(args.worlds):
        print(f"{w:5d}  {progress[w]:8.3f}  {placement['offset'][w] * 1000:11.2f}  "
              f"{placement['depth'][w] * 1000:10.2f}  {placement['tilt'][w]:10.2f}")


if __name__ == "__main__":
    main()
