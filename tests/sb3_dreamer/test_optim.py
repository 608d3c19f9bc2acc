"""LaProp + adaptive gradient clipping against hand-computed steps."""

import pytest
import torch

from sb3_dreamer.optim import LaProp


def test_agc_clips_relative_to_parameter_norm_then_laprop_step():
    w = torch.nn.Parameter(torch.tensor([3.0, 4.0]))  # ||w|| = 5, AGC bound 0.3 * 5 = 1.5
    opt = LaProp([w], lr=0.1, warmup=0)
    w.grad = torch.tensor([10.0, 0.0])  # clipped to [1.5, 0]
    opt.step()
    # nu_hat = 1.5^2 -> normalised gradient [1, 0]; bias-corrected momentum [1, 0]; step -lr.
    torch.testing.assert_close(w.detach(), torch.tensor([2.9, 4.0]))
    state = opt.state[w]
    torch.testing.assert_close(state["nu"], torch.tensor([0.001 * 2.25, 0.0]))
    torch.testing.assert_close(state["mu"], torch.tensor([0.1, 0.0]))


def test_momentum_is_taken_after_normalisation():
    w = torch.nn.Parameter(torch.tensor([100.0]))
    opt = LaProp([w], lr=1.0, agc=0.0, warmup=0, eps=0.0)
    for g in (1.0, 3.0):
        w.grad = torch.tensor([g])
        opt.step()
    # step 2: nu = 0.999*0.001*1 + 0.001*9; nu_hat = nu / (1 - 0.999^2); u = 3 / sqrt(nu_hat)
    nu = 0.999 * 0.001 + 0.001 * 9.0
    u2 = 3.0 / (nu / (1 - 0.999**2)) ** 0.5
    mu = 0.9 * 0.1 * 1.0 + 0.1 * u2
    expected = 100.0 - 1.0 - mu / (1 - 0.9**2)
    torch.testing.assert_close(w.detach(), torch.tensor([expected]))


def test_warmup_ramps_learning_rate_linearly():
    w = torch.nn.Parameter(torch.tensor([3.0, 4.0]))
    opt = LaProp([w], lr=0.1, warmup=10)
    w.grad = torch.tensor([10.0, 0.0])
    opt.step()
    torch.testing.assert_close(w.detach(), torch.tensor([2.99, 4.0]))


def test_parameters_without_gradient_are_untouched():
    a, b = torch.nn.Parameter(torch.ones(2)), torch.nn.Parameter(torch.ones(2))
    opt = LaProp([a, b], lr=0.1, warmup=0)
    a.grad = torch.ones(2)
    opt.step()
    assert torch.equal(b.detach(), torch.ones(2)) and b not in opt.state


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="betas"):
        LaProp([torch.nn.Parameter(torch.ones(1))], beta1=1.0)


def _per_tensor_only(monkeypatch):
    monkeypatch.setattr(LaProp, "_flat_moments", lambda self, index, params: None)


@pytest.mark.parametrize("agc", [0.3, 0.0])
def test_flat_moments_match_the_per_tensor_update(agc, monkeypatch):
    """The flat path (every tensor has a gradient) against the per-tensor foreach path, over steps
    that cross the warm-up, with a state dict round trip in the middle."""
    gen = torch.Generator().manual_seed(0)
    shapes = [(3, 4), (4,), (2, 2, 5), (1,)]
    start = [torch.randn(s, generator=gen) for s in shapes]
    grads = [[torch.randn(s, generator=gen) * 10 ** i for s in shapes] for i in range(6)]

    def run(flat: bool) -> list[torch.Tensor]:
        with monkeypatch.context() as patch:
            if not flat:
                _per_tensor_only(patch)
            params = [torch.nn.Parameter(t.clone()) for t in start]
            opt = LaProp(params, lr=0.1, agc=agc, warmup=3)
            for i, step_grads in enumerate(grads):
                if i == 3:
                    state = opt.state_dict()
                    opt = LaProp(params, lr=0.1, agc=agc, warmup=3)
                    opt.load_state_dict(state)
                for p, g in zip(params, step_grads):
                    p.grad = g.clone()
                opt.step()
            return [p.detach() for p in params] + [opt.state[p]["nu"] for p in params]

    for a, b in zip(run(True), run(False)):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7)


def test_flat_moments_back_the_per_tensor_state():
    params = [torch.nn.Parameter(torch.ones(3)), torch.nn.Parameter(torch.ones(2, 2))]
    opt = LaProp(params, lr=0.1, warmup=0)
    for p in params:
        p.grad = torch.ones_like(p)
    opt.step()
    flat = opt._flat[0]
    assert opt.state[params[1]]["nu"].data_ptr() == flat.nu[3:].data_ptr()
    assert opt.state[params[0]]["step"] is opt.state[params[1]]["step"]
