"""experiments/benchmark.py: its switches and one short run of the agent benchmark on CPU."""

from __future__ import annotations

import pytest

from experiments import benchmark


@pytest.mark.parametrize("flags, expected", [([], None), (["--compile"], True), (["--no-compile"], False)])
def test_compile_switch_is_on_off_or_the_device_default(flags, expected):
    assert benchmark.parse_args(flags).compile is expected


@pytest.mark.parametrize(("extra", "observed", "params"),
                         [([], "24-D", "0.04M"), (["--image", "16"], "16x16x3", "0.06M")])
def test_agent_benchmark_reports_its_row(capsys, extra, observed, params):
    args = benchmark.parse_args(["--size", "debug", "--device", "cpu", "--batch-size", "4", "--batch-length", "8",
                                 "--updates", "2", "--warmup", "1", "--no-compile", *extra])
    benchmark.agent_benchmark(args)
    header, row = capsys.readouterr().out.strip().splitlines()[-2:]
    assert "ms/update" in header and "behaviour ms" in header
    assert row.split()[:5] == ["debug", observed, params, "4x8", "eager+fp32"]
