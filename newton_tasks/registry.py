"""Task ids -> task classes, and Gymnasium registration of their one-world versions.

To add a task, add one line to ``TASKS``: ``"MyTask-v0": "newton_tasks.tasks.my_task:MyTask",``.
Classes are imported on first use, so a task's kernels compile only when it is made.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

import gymnasium as gym

if TYPE_CHECKING:
    from .task import Task

TASKS: dict[str, str] = {
    "OrbitalNavigation-v0": "newton_tasks.tasks.orbital_navigation:OrbitalNavigation",
    "Screwdriving-v0": "newton_tasks.tasks.screwdriving:Screwdriving",
    "PlanetaryTraversal-v0": "newton_tasks.tasks.planetary_traversal:PlanetaryTraversal",
}
"""Registered task ids and the ``module:Class`` implementing each."""

GYM_NAMESPACE = "newton_tasks"


def get_task_class(task_id: str) -> type[Task]:
    """The task class registered as ``task_id``.

    Raises:
        ValueError: ``task_id`` is not registered.
    """
    if task_id not in TASKS:
        raise ValueError(f"unknown task {task_id!r}; registered tasks: {', '.join(sorted(TASKS))}")
    module_name, class_name = TASKS[task_id].split(":")
    return getattr(importlib.import_module(module_name), class_name)


def register_gymnasium_envs() -> None:
    """Register ``newton_tasks/<task id>`` (one world, numpy) for every task id with Gymnasium."""
    for task_id in TASKS:
        env_id = f"{GYM_NAMESPACE}/{task_id}"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="newton_tasks.gym_env:NewtonGymEnv", kwargs={"task_id": task_id})
