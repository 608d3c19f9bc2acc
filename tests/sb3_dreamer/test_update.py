"""The update's torch.compile switch: the loops and imagination losses as Dynamo captures them compute the eager
update, and a failed compile falls back to eager code with a warning instead of stopping training."""

import functools

import pytest
import torch

from experiments.toy import PointReach
from sb3_dreamer import DreamerV3
from tests.conftest import TEST_KWARGS


def _trained(compile: bool) -> DreamerV3:
    model = DreamerV3("MlpPolicy", PointReach(), seed=0, compile=compile, **TEST_KWARGS)
    model.learn(80)  # collects 64 steps, then a few updates
    return model


def test_dynamo_captured_loops_compute_the_eager_update(monkeypatch):
    # Dynamo traces the loops as torch.compile does, then runs the traced graph as it stands,
    # without an inductor build (minutes on a CPU): same ops, same random numbers.
    monkeypatch.setattr(torch, "compile", functools.partial(torch.compile, backend="eager"))
    torch._dynamo.reset()
    compiled = _trained(compile=True)
    assert compiled._updater.compile and compiled._n_updates > 0
    assert compiled.policy.world_model.rssm.observe_loop_step is not compiled.policy.world_model.rssm.observe_step
    behavior = compiled.policy.behavior
    assert behavior.imagination_loss_run is not behavior.imagination_loss
    eager = _trained(compile=False)
    for (name, a), b in zip(compiled.policy.state_dict().items(), eager.policy.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)


def test_failed_compile_falls_back_to_eager_loops(monkeypatch):
    def broken_compile(fn, **kwargs):
        def raises(*args, **kw):
            raise RuntimeError("no compiler here")
        return raises

    monkeypatch.setattr(torch, "compile", broken_compile)
    with pytest.warns(UserWarning, match="torch.compile of the DreamerV3 loops failed"):
        model = _trained(compile=True)
    assert not model._updater.compile and model._n_updates > 0
    assert all(torch.isfinite(p).all() for p in model.policy.parameters())
