"""Shared fixtures: one small trained agent for the API tests, so it is built only once."""

from __future__ import annotations

import pytest
import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3, presets

# Tiny models are launch-bound: one intra-op thread avoids spin-waiting on the 2-core CI machine.
torch.set_num_threads(1)

#: The CPU preset at a quarter of its train ratio and with the warm-up cut further, for API tests
#: that need a few dozen updates, not learning.
TEST_KWARGS = {**presets.CPU, "train_ratio": 64.0, "learning_starts": 64,
               "config": {**presets.CPU["config"], "warmup": 10}}


@pytest.fixture(scope="session")
def trained_model() -> DreamerV3:
    """A CPU-preset agent on PointReach after 300 env steps (a few dozen updates)."""
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(300)
    return model
