"""Argument types of the example scripts: a bad value stops the script at parsing, naming it,
instead of falling back to a default or running with it."""

from __future__ import annotations

import argparse
import ast
import math


def _at_least(kind: type, low: float, strict: bool, what: str):
    """An argparse type for numbers of ``kind`` above ``low`` (or at it, unless ``strict``)."""

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    parse.__name__ = f"{'positive' if strict else 'non_negative'}_{kind.__name__}"
    parse.__doc__ = f"Parse {what}."
    return parse


positive_int = _at_least(int, 0, True, "a positive integer")
"""Steps, worlds, episodes."""
non_negative_int = _at_least(int, 0, False, "an integer >= 0")
"""Seeds, and intervals where 0 means off."""
positive_float = _at_least(float, 0.0, True, "a finite number > 0")
"""Minutes, seconds."""
non_negative_float = _at_least(float, 0.0, False, "a finite number >= 0")
"""Weights, noise."""


def task_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` with a Python-literal value, e.g. ``target_step=(0.02, 0.08)``."""
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"--option wants KEY=VALUE, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError) as error:
        raise argparse.ArgumentTypeError(f"--option {key}: {value!r} is not a Python literal") from error
