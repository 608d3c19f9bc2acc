"""The agent's and the tasks' integer checks accept and refuse the same values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from newton_tasks import validation as task_checks
from sb3_dreamer import validation as agent_checks


@pytest.mark.parametrize("value", [3, np.int64(3), 1e5, np.float32(8.0)])
def test_both_accept_integers_and_integral_floats(value):
    assert agent_checks.check_int("n", value, low=1) == task_checks.check_int("n", value, low=1) == int(value)


@pytest.mark.parametrize("value", [2.5, True, "3", None, math.inf, math.nan])
def test_both_refuse_non_integers(value):
    with pytest.raises(TypeError, match="must be an integer"):
        agent_checks.check_int("n", value, low=1)
    with pytest.raises(TypeError, match="must be an integer"):
        task_checks.check_int("n", value, low=1)


def test_both_refuse_integers_out_of_range():
    with pytest.raises(ValueError):
        agent_checks.check_int("n", 0, low=1)
    with pytest.raises(ValueError):
        task_checks.check_int("n", 0, low=1)
