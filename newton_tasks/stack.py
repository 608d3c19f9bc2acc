"""The physics stack the tasks are verified on, and a check that the installed one lies inside it.

Newton, MuJoCo Warp and MuJoCo move in lock-step (newton 1.9 needs a newer mujoco-warp than 1.8),
and an untested combination fails deep inside the solver, once per env. The bounds are
sb3-dreamer's own requirements (``setup.cfg``); ``constraints.txt`` pins the exact set the suite
last passed on. ``import newton_tasks`` runs :func:`check_stack`, so a release outside the bounds
shows up as one line naming the package.
"""

from __future__ import annotations

import importlib.metadata
import os
import warnings
from collections.abc import Mapping

from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.version import InvalidVersion, Version

#: The distributions whose versions must agree with each other for the tasks to run.
PHYSICS_STACK = ("warp-lang", "newton", "mujoco", "mujoco-warp")
#: Set to 1 to import with an unverified stack anyway (a warning replaces the error).
ALLOW_UNVERIFIED = "NEWTON_TASKS_ALLOW_UNVERIFIED_STACK"
#: The distribution whose requirements hold the bounds.
DISTRIBUTION = "sb3-dreamer"


class UnverifiedStackError(ImportError):
    """The installed physics stack lies outside the verified bounds."""


def verified_bounds() -> dict[str, SpecifierSet]:
    """The version bounds of :data:`PHYSICS_STACK` in sb3-dreamer's installed requirements.

    Empty when sb3-dreamer is not installed (the package imported from a source tree), since
    then no resolver chose the versions and there are no bounds to hold them to.
    """
    try:
        requirements = importlib.metadata.requires(DISTRIBUTION) or []
    except importlib.metadata.PackageNotFoundError:
        return {}
    bounds = {}
    for line in requirements:
        requirement = Requirement(line)
        if requirement.marker is None and requirement.name in PHYSICS_STACK:
            bounds[requirement.name] = requirement.specifier
    return bounds


def installed_versions() -> dict[str, str | None]:
    """The installed version of each package of :data:`PHYSICS_STACK` (None if absent)."""
    versions: dict[str, str | None] = {}
    for name in PHYSICS_STACK:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def stack_problems(installed: Mapping[str, str | None], bounds: Mapping[str, SpecifierSet]) -> list[str]:
    """One line per package of ``bounds`` whose ``installed`` version is missing or out of bounds."""
    problems = []
    for name, specifier in bounds.items():
        version = installed.get(name)
        if version is None:
            problems.append(f"{name} is not installed (verified: {name}{_lower_first(specifier)})")
            continue
        try:
            inside = specifier.contains(Version(version), prereleases=True)
        except InvalidVersion:
            inside = False
        if not inside:
            problems.append(f"{name} {version} is outside the verified {name}{_lower_first(specifier)}")
    return problems


def _lower_first(specifier: SpecifierSet) -> str:
    """``>=1.8,<1.9`` rather than packaging's alphabetical ``<1.9,>=1.8``."""
    return ",".join(sorted((str(s) for s in specifier), key=lambda s: not s.startswith(">")))


def check_stack(installed: Mapping[str, str | None] | None = None,
                bounds: Mapping[str, SpecifierSet] | None = None) -> None:
    """Raise :class:`UnverifiedStackError` if the physics stack lies outside its verified bounds.

    :param installed: package name to version; the installed versions by default.
    :param bounds: package name to specifier; sb3-dreamer's requirements by default.
    """
    installed = installed_versions() if installed is None else installed
    bounds = verified_bounds() if bounds is None else bounds
    problems = stack_problems(installed, bounds)
    if not problems:
        return
    message = (f"{'; '.join(problems)}. Install the verified set with "
               f"'pip install -e . -c constraints.txt', or set {ALLOW_UNVERIFIED}=1 to try this one.")
    if os.environ.get(ALLOW_UNVERIFIED) == "1":
        warnings.warn(message, stacklevel=2)
        return
    raise UnverifiedStackError(message)
