"""The adaptation loop continues a trained model: no prefill wait, optimiser moments carried over."""

import torch
from stable_baselines3.common.callbacks import BaseCallback

from sb3_dreamer import DreamerV3
from sb3_dreamer.adaptation import UpdateCounter
from tests.conftest import TEST_KWARGS
from tests.toy_envs import PointReach


class _GrabUpdater(BaseCallback):
    def _on_step(self) -> bool:
        self.updater = self.locals["updater"]
        return True


def test_adaptation_trains_from_the_first_sequence_and_keeps_the_moments():
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, **TEST_KWARGS)
    model.learn(150)
    pretrained_steps = {p: model.policy.optimizer.state[p]["step"].item() for p in model.policy.actor.parameters()}
    model.learning_starts = 10**9  # a pre-training prefill must not delay adaptation
    grab, updates = _GrabUpdater(), UpdateCounter()
    before = model._n_updates
    model.adapt(PointReach(gain=-0.3), steps=80, train_ratio=64.0, callback=[grab, updates])
    # 80 - 32 steps after the first full sequence at ratio 64 / (8 x 32): about 12 updates
    assert updates.updates >= 10 and model._n_updates == before
    state = grab.updater.optimizer.state
    for param, steps in pretrained_steps.items():
        assert state[param]["step"].item() > steps  # continued from pre-training, not restarted
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())
