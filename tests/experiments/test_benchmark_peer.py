"""experiments/benchmark_peer.py: its options and the check that --peer holds a r2dreamer source (no timing)."""

from __future__ import annotations

import pathlib

import pytest

from experiments import benchmark_peer


def _fake_peer(root: pathlib.Path) -> pathlib.Path:
    for name in benchmark_peer.PEER_FILES:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("")
    return root


def test_options_parse_with_a_peer_source(tmp_path):
    args = benchmark_peer.parse_args(["--peer", str(_fake_peer(tmp_path)), "--batch-size", "8", "--batch-length", "32",
                                      "--imag-last", "8", "--compile", "--threads", "1"])
    assert args.peer == tmp_path.resolve()
    assert (args.size, args.batch_size, args.batch_length, args.imag_last) == ("size1m", 8, 32, 8)
    assert args.compile and args.threads == 1 and (args.obs_dim, args.action_dim) == (39, 12)


@pytest.mark.parametrize("make", [lambda p: p / "absent", lambda p: p])
def test_a_path_without_r2dreamer_fails_clearly(tmp_path, make, capsys):
    with pytest.raises(SystemExit):
        benchmark_peer.parse_args(["--peer", str(make(tmp_path))])
    assert "NM512/r2dreamer source tree" in capsys.readouterr().err


def test_a_partial_tree_names_what_is_missing(tmp_path):
    _fake_peer(tmp_path)
    (tmp_path / "rssm.py").unlink()
    with pytest.raises(ValueError, match=r"missing rssm\.py"):
        benchmark_peer.check_peer_source(tmp_path)


def test_peer_is_required(capsys):
    with pytest.raises(SystemExit):
        benchmark_peer.parse_args([])
    assert "--peer" in capsys.readouterr().err
