"""Import an example script as the scripts import each other: with ``examples/`` on ``sys.path``,
so that its sibling imports (``cli``, ``tasks``, ...) resolve wherever the test runs."""

from __future__ import annotations

import importlib
import pathlib
import sys
from types import ModuleType

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def load_example(name: str) -> ModuleType:
    """``examples/<name>.py`` as a module."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    return importlib.import_module(name)
