"""Every public argument checked in one place, before any work is done.

Each check raises with the argument's name, the value given and the valid range: ``TypeError``
for a value of the wrong kind, ``ValueError`` for one out of range. Nothing is clipped or
silently replaced.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

import torch
from gymnasium import spaces

from sb3_dreamer.presets import SIZES, DreamerConfig

#: Record fields of the replay besides the observations; an observation key may not take one.
REPLAY_FIELDS = ("action", "reward", "is_first", "is_last", "is_terminal", "demonstrated", "deter", "stoch")

INF = math.inf


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    if high == INF:
        return f"{'>' if low_open else '>='} {low:g}"
    if low == -INF:
        return f"{'<' if high_open else '<='} {high:g}"
    return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def check_real(name: str, value: Any, low: float = -INF, high: float = INF, *, low_open: bool = False,
               high_open: bool = False) -> float:
    """``value`` as a finite float in the interval; ``low_open``/``high_open`` exclude the ends."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}={value!r} must be a real number {_interval(low, high, low_open, high_open)}")
    value = float(value)
    inside = (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not math.isfinite(value) or not inside:
        raise ValueError(f"{name}={value!r} is out of range: need a finite number "
                         f"{_interval(low, high, low_open, high_open)}")
    return value


def check_int(name: str, value: Any, low: int = 0, high: float = INF) -> int:
    """``value`` as an int in ``[low, high]``; integral floats such as ``1e5`` are accepted."""
    integral = isinstance(value, numbers.Integral) or (isinstance(value, numbers.Real) and float(value).is_integer())
    if isinstance(value, bool) or not integral:
        raise TypeError(f"{name}={value!r} must be an integer {_interval(low, high, False, False)}")
    if not low <= value <= high:
        raise ValueError(f"{name}={value!r} is out of range: need an integer {_interval(low, high, False, False)}")
    return int(value)


def check_optional_bool(name: str, value: Any) -> bool | None:
    if value is not None and not isinstance(value, bool):
        raise TypeError(f"{name}={value!r} must be True, False or None")
    return value


def check_choice(name: str, value: Any, choices, what: str = "value") -> Any:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"unknown {what} {name}={value!r}; choose one of {sorted(choices)}")
    return value


#: Valid range of each :class:`DreamerConfig` field: (low, high, low_open, high_open), ints marked.
_POSITIVE = (0.0, INF, True, False)
_NON_NEGATIVE = (0.0, INF, False, False)
_UNIT_OPEN = (0.0, 1.0, False, True)
_RATE = (0.0, 1.0, True, False)
CONFIG_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    **{f"scale_{k}": _NON_NEGATIVE for k in ("rec", "rew", "con", "dyn", "rep", "policy", "value", "repval", "bc")},
    "free_nats": _NON_NEGATIVE, "unimix": _UNIT_OPEN, "imag_length": (1, INF, False, False),
    "imag_last": (0, INF, False, False), "horizon": (1, INF, False, False), "lam": (0.0, 1.0, False, False),
    "actent": _NON_NEGATIVE, "slowreg": _NON_NEGATIVE, "slow_critic_rate": _RATE, "retnorm_rate": _RATE,
    "retnorm_limit": _POSITIVE, "retnorm_low": (0.0, 100.0, False, False), "retnorm_high": (0.0, 100.0, False, False),
    "actor_min_std": _POSITIVE, "actor_max_std": _POSITIVE, "actor_outscale": _NON_NEGATIVE,
    "actor_unimix": _UNIT_OPEN, "agc": _NON_NEGATIVE, "eps": _NON_NEGATIVE, "beta1": _UNIT_OPEN,
    "beta2": _UNIT_OPEN, "warmup": (0, INF, False, False),
}


def make_config(overrides: Any) -> DreamerConfig:
    """The recipe's :class:`DreamerConfig` with the ``config`` overrides (a mapping) applied."""
    if overrides is None:
        return DreamerConfig()
    if not isinstance(overrides, Mapping):
        raise TypeError(f"config={overrides!r} must be a dict of DreamerConfig fields")
    return DreamerConfig().updated(**overrides)


def check_config(config: DreamerConfig, batch_length: int) -> None:
    """Every hyper-parameter of ``config`` in its range; the pairs that must be ordered, ordered."""
    if not isinstance(config, DreamerConfig):
        raise TypeError(f"dreamer_config={config!r} must be a DreamerConfig")
    for field in fields(config):
        low, high, low_open, high_open = CONFIG_RANGES[field.name]
        value = getattr(config, field.name)
        name = f"config[{field.name!r}]"
        if field.type in ("int", int):
            check_int(name, value, int(low), high)
        else:
            check_real(name, value, low, high, low_open=low_open, high_open=high_open)
    check_int("config['imag_last']", config.imag_last, 0, batch_length)
    if config.retnorm_low >= config.retnorm_high:
        raise ValueError(f"config['retnorm_low']={config.retnorm_low} must be below "
                         f"config['retnorm_high']={config.retnorm_high}")
    if config.actor_min_std > config.actor_max_std:
        raise ValueError(f"config['actor_min_std']={config.actor_min_std} must not exceed "
                         f"config['actor_max_std']={config.actor_max_std}")


def check_observation_space(space: spaces.Space) -> None:
    """Refuse what the replay and encoder cannot hold: empty spaces and keys that clash with replay fields."""
    if isinstance(space, spaces.Dict):
        if not space.spaces:
            raise ValueError("observation_space is an empty Dict; it needs at least one Box entry")
        clashes = sorted(set(space.spaces) & set(REPLAY_FIELDS))
        if clashes:
            raise ValueError(f"observation keys {clashes} clash with replay fields {list(REPLAY_FIELDS)}; "
                             "rename them (e.g. with a gymnasium ObservationWrapper)")
        items = dict(space.spaces)
    else:
        items = {"observation": space}
    for key, sub in items.items():
        shape = getattr(sub, "shape", None)
        if isinstance(sub, spaces.Box) and shape and math.prod(shape) == 0:
            raise ValueError(f"observation {key!r} has shape {shape} with no elements; need at least one")


def check_action_space(space: spaces.Space) -> None:
    if isinstance(space, spaces.Box) and space.shape and math.prod(space.shape) == 0:
        raise ValueError(f"action_space has shape {space.shape} with no elements; need at least one")


def check_model_arguments(model: Any) -> None:
    """The constructor arguments of a DreamerV3 (or those a ``load`` override or ``custom_objects``
    set), stored back as plain floats and ints."""
    lr = model.learning_rate
    if callable(lr):
        raise TypeError("learning_rate must be a constant; the recipe's warm-up is built in (config['warmup'])")
    model.learning_rate = check_real("learning_rate", lr, 0.0, low_open=True)
    check_choice("size", model.size, SIZES, "model size")
    model.train_ratio = check_real("train_ratio", model.train_ratio, 0.0, low_open=True)
    model.batch_size = check_int("batch_size", model.batch_size, 1)
    model.batch_length = check_int("batch_length", model.batch_length, 2)
    model.buffer_size = check_int("buffer_size", model.buffer_size, 1)
    model.learning_starts = check_int("learning_starts", model.learning_starts, 0)
    check_int("stats_window_size", model._stats_window_size, 1)
    for name in ("cuda_graph", "amp", "compile"):
        check_optional_bool(name, getattr(model, name))
    for name in ("num_timesteps", "_n_updates", "_episode_num"):  # counters a load's custom_objects may set
        setattr(model, name, check_int(name, getattr(model, name), 0))
    model._update_credit = check_real("_update_credit", model._update_credit, 0.0)
    check_config(model.dreamer_config, model.batch_length)
    check_observation_space(model.observation_space)
    check_action_space(model.action_space)


def check_policy(policy: Any, policy_aliases: Mapping[str, type]) -> None:
    """A policy alias (``"MlpPolicy"``, ...) or a policy class."""
    if isinstance(policy, str):
        check_choice("policy", policy, sorted(policy_aliases), "policy")
    elif not isinstance(policy, type):
        raise TypeError(f"policy must be one of {sorted(policy_aliases)} or a DreamerPolicy class, got {policy!r}")


def check_seed(seed: Any) -> None:
    """None, or an integer numpy's generators take: [0, 2^32)."""
    if seed is not None:
        check_int("seed", seed, 0, 2**32 - 1)


def check_device(device: Any) -> None:
    """``"auto"``, a device name or a ``torch.device``; a CUDA device asked for on a machine without
    one gets a warning, where SB3 falls back to the CPU without a word."""
    if not isinstance(device, (str, torch.device)):
        raise TypeError(f"device must be 'auto', a device name or a torch.device, got {device!r}")
    if device == "auto":
        return
    try:
        kind = torch.device(device).type
    except RuntimeError as error:
        raise ValueError(f"device={device!r} is not a torch device: {error}") from None
    if kind == "cuda" and not torch.cuda.is_available():
        warnings.warn(f"device={str(device)!r} was asked for, but no CUDA device is available: running on the CPU",
                      stacklevel=3)


def check_capacity(buffer_size: int, n_envs: int, batch_length: int) -> None:
    """The replay must hold one replayed sequence (``batch_length + 1`` steps) in every env stream."""
    need = n_envs * (batch_length + 1)
    if buffer_size < need:
        raise ValueError(f"buffer_size={buffer_size} is out of range: {n_envs} env stream(s) of "
                         f"batch_length + 1 = {batch_length + 1} steps need buffer_size >= {need}")


def check_learn_arguments(total_timesteps: Any, log_interval: Any, tb_log_name: Any) -> int:
    """``learn``'s arguments; returns ``total_timesteps`` as an int."""
    total = check_int("total_timesteps", total_timesteps, 0)
    if log_interval is not None:
        check_int("log_interval", log_interval, 1)
    if not isinstance(tb_log_name, str):
        raise TypeError(f"tb_log_name={tb_log_name!r} must be a string")
    return total


def check_demonstration(demonstrator: Any, action_noise: Any) -> None:
    """A demonstrator (a callable, or None for the actor) and the action noise added to what acts."""
    if demonstrator is not None and not callable(demonstrator):
        raise TypeError(f"demonstrator must be callable (observations, episode_starts) -> actions, "
                        f"got {demonstrator!r}")
    check_real("action_noise", action_noise, 0.0)


def check_adaptation_arguments(minutes: Any, steps: Any, train_ratio: Any, world_model_lr: Any,
                               actor_critic_lr: Any, action_noise: Any, policy_anchor: Any, log_interval: Any,
                               tb_log_name: Any) -> None:
    """``reward_free_adapt``'s and ``adapt``'s arguments (``freeze`` is checked by FreezePolicy)."""
    if steps is None:
        check_real("minutes", minutes, 0.0, low_open=True)
    else:
        check_int("steps", steps, 1)
    check_real("train_ratio", train_ratio, 0.0, low_open=True)
    check_real("world_model_lr", world_model_lr, 0.0, low_open=True)
    if actor_critic_lr is not None:
        check_real("actor_critic_lr", actor_critic_lr, 0.0, low_open=True)
    check_real("action_noise", action_noise, 0.0)
    check_real("policy_anchor", policy_anchor, 0.0)
    check_learn_arguments(0, log_interval, tb_log_name)
