"""Robot tasks on NVIDIA Newton/Warp as Stable-Baselines3 ``VecEnv``s, on GPU or CPU.

``make_vec_env("OrbitalNavigation-v0", num_envs=512)`` builds many worlds in one Newton model;
``gymnasium.make("newton_tasks/OrbitalNavigation-v0")`` gives one world as a Gymnasium env.
"""

from .stack import check_stack

check_stack()  # before Newton is used: an unverified release fails here in one line, not in the solver

from .degradation import ActuatorFailure, Degradation, MountMisalignment  # noqa: E402
from .randomization import Randomization  # noqa: E402
from .registry import TASKS, get_task_class, register_gymnasium_envs  # noqa: E402
from .task import Sim, Task, TaskConfig  # noqa: E402
from .vec_env import NewtonVecEnv, make_vec_env  # noqa: E402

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
