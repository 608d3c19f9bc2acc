"""Callbacks the tests use to see inside a run of ``learn`` or adaptation."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback


class CountUpdates(BaseCallback):
    """The gradient updates one run made. Adaptation restores the model's ``_n_updates`` when it
    ends, so the count must be read while the run is still going."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0
        self._start = 0

    def _on_training_start(self) -> None:
        self._start = self.model._n_updates

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.count = self.model._n_updates - self._start
