"""Robot tasks on NVIDIA Newton/Warp as Stable-Baselines3 ``VecEnv``s, on GPU or CPU.

``make_vec_env("OrbitalNavigation-v0", num_envs=512)`` builds many worlds in one Newton model;
``gymnasium.make("newton_tasks/OrbitalNavigation-v0")`` gives one world as a Gymnasium env.
"""

from .degradation import ActuatorFailure, Degradation, MountMisalignment
from .randomization import Randomization
from .registry import TASKS, get_task_class, register_gymnasium_envs
from .task import Sim, Task, TaskConfig
from .vec_env import NewtonVecEnv, make_vec_env

register_gymnasium_envs()

__all__ = [
    "TASKS",
    "ActuatorFailure",
    "Degradation",
    "MountMisalignment",
    "NewtonVecEnv",
    "Randomization",
    "Sim",
    "Task",
    "TaskConfig",
    "get_task_class",
    "make_vec_env",
    "register_gymnasium_envs",
]
