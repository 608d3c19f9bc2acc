"""The example scripts' argument types: bad counts, times and options stop the script at parsing
with a message naming the value, before any model is built or any file written."""

from __future__ import annotations

import argparse
import importlib
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "examples"))
import cli
import pretrain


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


@pytest.mark.parametrize("argv", [["--steps", "-5"], ["--steps", "0"], ["--envs", "0"], ["--eval-every", "-1"],
                                  ["--eval-worlds", "0"], ["--seed", "-3"], ["--option", "target_step"]])
def test_pretrain_refuses_bad_arguments_before_it_writes(argv, tmp_path, capsys):
    out = tmp_path / "model.zip"
    out.write_bytes(b"a trained model")
    with pytest.raises(SystemExit) as exit_:
        pretrain.main([*argv, "--out", str(out)])
    assert exit_.value.code == 2 and argv[0] in capsys.readouterr().err
    assert out.read_bytes() == b"a trained model"


@pytest.mark.parametrize("script", ["adapt", "quickstart", "reproduce_paper"])
def test_user_scripts_refuse_non_positive_episodes(script, capsys):
    with pytest.raises(SystemExit):
        importlib.import_module(script).main(["--episodes", "0"])
    assert "--episodes: must be a positive integer, got 0" in capsys.readouterr().err


def test_every_numeric_argument_of_the_examples_is_range_checked():
    """No example parses a count or a time with a bare ``int``/``float`` (which takes -5 or 0 as
    given); ``--log-std-init``, a log, is the one real number without a range."""
    examples = pathlib.Path(cli.__file__).parent
    bare = [f"{path.name}:{number}: {line.strip()}"
            for path in sorted(examples.glob("*.py"))
            for number, line in enumerate(path.read_text().splitlines(), 1)
            if "add_argument(" in line and ("type=int" in line or "type=float" in line)
            and "--log-std-init" not in line]
    assert not bare, "\n".join(bare)
