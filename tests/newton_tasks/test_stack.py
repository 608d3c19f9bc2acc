"""The verified physics stack: the installed set lies inside setup.cfg's bounds, constraints.txt pins
a set inside them, and a release outside them fails the import in one line naming the package."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
from packaging.requirements import Requirement

from newton_tasks.stack import (
    ALLOW_UNVERIFIED,
    PHYSICS_STACK,
    UnverifiedStackError,
    check_stack,
    installed_versions,
    verified_bounds,
)

ROOT = pathlib.Path(__file__).resolve().parents[2]
CONSTRAINTS = ROOT / "constraints.txt"


def _pins() -> dict[str, str]:
    lines = [line.strip() for line in CONSTRAINTS.read_text().splitlines()]
    requirements = [Requirement(line) for line in lines if line and not line.startswith("#")]
    return {r.name: str(r.specifier).removeprefix("==") for r in requirements if str(r.specifier).startswith("==")}


def test_every_package_of_the_stack_is_bounded_and_the_installed_set_passes():
    assert sorted(verified_bounds()) == sorted(PHYSICS_STACK)
    check_stack()


def test_constraints_pin_every_package_inside_the_bounds():
    pins = _pins()
    assert sorted(pins) == sorted(PHYSICS_STACK)
    check_stack(pins)


@pytest.mark.parametrize(("name", "version"), [("newton", "1.9.0"), ("mujoco-warp", "4.2.0"),
                                               ("warp-lang", "1.19.0"), ("mujoco", "not-a-version")])
def test_a_version_outside_the_bounds_fails_in_one_line_naming_it(name, version):
    installed = {**_pins(), name: version}
    with pytest.raises(UnverifiedStackError) as error:
        check_stack(installed)
    message = str(error.value)
    assert "\n" not in message and f"{name} {version} is outside the verified {name}" in message
    assert "constraints.txt" in message and message.count(" is outside ") == 1


def test_the_readme_names_the_pinned_set_and_installs_with_it():
    readme = (ROOT / "README.md").read_text()
    verified = ", ".join(f"{name} {version}" for name, version in _pins().items())
    assert f"**Verified physics stack:** {verified}" in " ".join(readme.split())
    commands = [line for line in readme.splitlines() if line.startswith("pip install torch==")]
    assert len(commands) == 2 and all("-c constraints.txt" in line for line in commands)


def test_a_missing_package_is_named():
    with pytest.raises(UnverifiedStackError, match="mujoco-warp is not installed"):
        check_stack({**_pins(), "mujoco-warp": None})


def test_the_override_turns_the_error_into_a_warning(monkeypatch):
    monkeypatch.setenv(ALLOW_UNVERIFIED, "1")
    with pytest.warns(UserWarning, match="newton 1.9.0 is outside"):
        check_stack({**_pins(), "newton": "1.9.0"})


def test_importing_newton_tasks_with_an_unverified_newton_fails_before_newton_is_used():
    # The subprocess reports newton 1.9.0 as installed; the import must stop at the check.
    code = (
        "import importlib.metadata as m, sys\n"
        "real = m.version\n"
        "m.version = lambda name: '1.9.0' if name == 'newton' else real(name)\n"
        "try:\n"
        "    import newton_tasks\n"
        "except ImportError as error:\n"
        "    print(type(error).__name__, error)\n"
        "    print('newton_tasks.vec_env' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            env={k: v for k, v in os.environ.items() if k != ALLOW_UNVERIFIED})
    first, loaded = result.stdout.splitlines()
    assert first.startswith("UnverifiedStackError newton 1.9.0 is outside the verified newton"), result.stdout
    assert loaded == "False"


def test_installed_versions_reports_every_package():
    versions = installed_versions()
    assert sorted(versions) == sorted(PHYSICS_STACK) and all(versions.values())
