"""The scripts' argument types (``experiments.cli``): bad counts, times and options stop a script at
parsing with a message naming the value, before any model is built or any file written. Each
script's own refusals are tested beside it (``tests/examples/``, ``tests/experiments/``)."""

from __future__ import annotations

import argparse
import pathlib

import pytest

from experiments import cli

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("kind", "good", "bad"), [
    (cli.positive_int, {"1": 1, "600": 600}, ["0", "-5", "1.5", "1e5", "x"]),
    (cli.non_negative_int, {"0": 0, "7": 7}, ["-1", "nan", "2.0"]),
    (cli.positive_float, {"0.5": 0.5, "60": 60.0}, ["0", "-1", "nan", "inf", "x"]),
    (cli.non_negative_float, {"0": 0.0, "10": 10.0}, ["-0.1", "nan", "inf"]),
])
def test_argument_types_accept_their_range_and_name_what_they_refuse(kind, good, bad):
    for text, value in good.items():
        assert kind(text) == value
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError, match="must be"):
            kind(text)


def test_every_numeric_argument_of_the_examples_is_range_checked():
    """No example or experiment parses a count or a time with a bare ``int``/``float`` (which takes
    -5 or 0 as given); ``--log-std-init``, a log, is the one real number without a range."""
    scripts = sorted([*(ROOT / "examples").glob("*.py"), *(ROOT / "experiments").glob("*.py")])
    assert len(scripts) > 20
    bare = [f"{path.relative_to(ROOT)}:{number}: {line.strip()}"
            for path in scripts
            for number, line in enumerate(path.read_text().splitlines(), 1)
            if "add_argument(" in line and ("type=int" in line or "type=float" in line)
            and "--log-std-init" not in line]
    assert not bare, "\n".join(bare)
