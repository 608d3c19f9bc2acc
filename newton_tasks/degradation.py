"""Failure modes as data: a name maps to a change of the robot that a task applies to chosen worlds.

A degradation is not a fork of the task. The task lists the failure modes it supports in
``Task.degradations`` and interprets each kind in ``Task.apply_degradation``;
``NewtonVecEnv.set_degradation(name_or_None)`` switches them at run time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Degradation:
    """A named failure mode of a robot."""

    name: str
    description: str


@dataclass(frozen=True)
class ActuatorFailure(Degradation):
    """Some actuators (thrusters, joint drives) fail; their actions have no effect.

    ``mode="off"`` means the failed actuators exert nothing; ``mode="lock"`` means the joints they
    drive are held at the position they had when the failure was applied.
    """

    actuators: tuple[int, ...] = ()
    mode: Literal["off", "lock"] = "off"


@dataclass(frozen=True)
class MountMisalignment(Degradation):
    """A tool is mounted bent by ``angle_deg`` about ``axis`` of its mount frame, unseen by the robot."""

    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    angle_deg: float = 0.0


def resolve_degradation(available: Mapping[str, Degradation], name: str | Degradation | None,
                        task_id: str) -> Degradation | None:
    """Return the degradation called ``name`` among ``available`` (``None`` means nominal).

    Raises:
        TypeError: ``name`` is neither a string, a ``Degradation`` nor ``None``.
        ValueError: ``name`` is not one of the task's degradations (a ``Degradation`` must equal one).
    """
    if name is None:
        return None
    if not isinstance(name, (str, Degradation)):
        raise TypeError(f"degradation must be a name, a Degradation or None, got {name!r}")
    key = name.name if isinstance(name, Degradation) else name
    if key not in available:
        known = ", ".join(sorted(available)) or "none"
        raise ValueError(f"unknown degradation {key!r} for {task_id}; available: {known}")
    if isinstance(name, Degradation) and name != available[key]:
        raise ValueError(f"degradation {name!r} differs from {task_id}'s {key!r} ({available[key]!r}); "
                         "pass its name")
    return available[key]
