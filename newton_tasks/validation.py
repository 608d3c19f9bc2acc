"""Argument checks for ``make_vec_env``, task configs and randomisation terms.

Each check names the argument, the value and the valid range, and returns the value unchanged
(or as the plain Python type it stands for); nothing is clipped. Wrong types raise ``TypeError``,
values out of range ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Sequence
from typing import Any

import numpy as np


def _range_text(low: float | None, high: float | None, low_open: bool = False) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low}")
    if high is not None:
        parts.append(f"<= {high}")
    return " and ".join(parts)


def check_bool(name: str, value: Any) -> bool:
    """``value`` as a ``bool`` (numbers and strings are refused)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an ``int`` in ``[low, high]``; integral floats such as ``1e5`` are accepted, as
    ``sb3_dreamer``'s checks do, while bools and non-integral numbers are refused."""
    valid = _range_text(low, high)
    integral = isinstance(value, (int, np.integer)) or (isinstance(value, (float, np.floating))
                                                         and math.isfinite(value) and float(value).is_integer())
    if isinstance(value, (bool, np.bool_)) or not integral:
        raise TypeError(f"{name} must be an integer{' ' + valid if valid else ''}, got {value!r}")
    value = int(value)
    if (low is not None and value < low) or (high is not None and value > high):
        raise ValueError(f"{name} must be an integer {valid}, got {value}")
    return value


def check_real(name: str, value: Any, low: float | None = None, high: float | None = None,
               low_open: bool = False) -> float:
    """``value`` as a finite ``float`` in ``[low, high]`` (``(low, high]`` with ``low_open``)."""
    valid = _range_text(low, high, low_open)
    what = f"a finite number{' ' + valid if valid else ''}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be {what}, got {value!r}")
    number = float(value)
    too_low = low is not None and (number <= low if low_open else number < low)
    if not math.isfinite(number) or too_low or (high is not None and number > high):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return number


def check_interval(name: str, value: Any, low: float, low_open: bool = False) -> tuple[float, float]:
    """``value`` as a ``(lo, hi)`` pair of finite floats with ``low <= lo <= hi`` (``low < lo`` with ``low_open``)."""
    valid = f"(lo, hi) of finite numbers with {low} {'<' if low_open else '<='} lo <= hi"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise TypeError(f"{name} must be {valid}, got {value!r}")
    lo, hi = (check_real(f"{name}[{i}]", v) for i, v in enumerate(value))
    if (lo <= low if low_open else lo < low) or lo > hi:
        raise ValueError(f"{name} must be {valid}, got {tuple(value)!r}")
    return lo, hi


def check_vector(name: str, value: Any, size: int, low: float | None = None) -> tuple[float, ...]:
    """``value`` as a tuple of ``size`` finite floats, each ``>= low``."""
    valid = f"{size} finite numbers{' >= ' + str(low) if low is not None else ''}"
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != size:
        raise TypeError(f"{name} must be {valid}, got {value!r}")
    return tuple(check_real(f"{name}[{i}]", v, low=low) for i, v in enumerate(value))


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    if not any(value is c or (type(value) is type(c) and value == c) for c in choices):
        raise ValueError(f"{name} must be one of {tuple(choices)!r}, got {value!r}")
    return value


def check_annotated(name: str, value: Any, hint: Any) -> Any:
    """``value`` checked against a dataclass field's type hint (``float``, ``int``, ``bool``, ``str``,
    ``tuple[...]``, ``Literal``, unions with ``None``, classes); sequences for tuples become tuples."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is float:
        check_real(name, value)
        return value
    if hint is int:
        return check_int(name, value)
    if hint is bool:
        return check_bool(name, value)
    if origin is typing.Literal:
        return check_choice(name, value, args)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        arms = [a for a in args if a is not type(None)]
        if len(arms) == 1:
            return check_annotated(name, value, arms[0])
        for arm in arms:
            try:
                return check_annotated(name, value, arm)
            except (TypeError, ValueError):
                continue
        raise TypeError(f"{name} must be {hint}, got {value!r}")
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            raise TypeError(f"{name} must be a tuple {hint}, got {value!r}")
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            raise TypeError(f"{name} must be a tuple of {len(items)} items ({hint}), got {value!r}")
        return tuple(check_annotated(f"{name}[{i}]", v, t) for i, (v, t) in enumerate(zip(value, items)))
    if isinstance(hint, type) and origin is None:
        if not isinstance(value, hint):
            raise TypeError(f"{name} must be a {hint.__qualname__}, got {value!r}")
    return value


def check_dataclass_fields(obj: Any) -> None:
    """Check every field of the frozen dataclass ``obj`` against its type hint, normalising tuples in place."""
    hints = typing.get_type_hints(type(obj))
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        checked = check_annotated(f"{type(obj).__qualname__}.{field.name}", value, hints[field.name])
        if isinstance(checked, tuple) and not isinstance(value, tuple):
            object.__setattr__(obj, field.name, checked)
