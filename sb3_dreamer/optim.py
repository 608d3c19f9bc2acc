"""LaProp with adaptive gradient clipping, DreamerV3's single optimiser.

Per parameter tensor: clip the gradient to ``agc * max(1e-3, ||param||)`` in norm, divide by the
bias-corrected RMS of past gradients (``beta2``), then take bias-corrected momentum (``beta1``)
of that normalised gradient (LaProp: momentum after normalisation, unlike Adam), and step with a
learning rate that ramps linearly from 0 over ``warmup`` updates.

The step counter is a tensor on the parameters' device and every operation is a ``torch._foreach``
kernel, so :meth:`LaProp.step` never synchronises with the host and can be captured in a CUDA graph.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch


class LaProp(torch.optim.Optimizer):
    """LaProp + AGC + linear warm-up; see the module docstring."""

    def __init__(
        self,
        params: Iterable[torch.nn.Parameter] | Iterable[dict],
        lr: float = 4e-5,
        beta1: float = 0.9,
        beta2: float = 0.999,
        eps: float = 1e-20,
        agc: float = 0.3,
        agc_min_norm: float = 1e-3,
        warmup: int = 1000,
    ) -> None:
        if lr < 0.0 or eps < 0.0 or agc < 0.0 or warmup < 0:
            raise ValueError(f"invalid LaProp settings: lr={lr}, eps={eps}, agc={agc}, warmup={warmup}")
        if not (0.0 <= beta1 < 1.0 and 0.0 <= beta2 < 1.0):
            raise ValueError(f"betas must lie in [0, 1): beta1={beta1}, beta2={beta2}")
        defaults = dict(lr=lr, beta1=beta1, beta2=beta2, eps=eps, agc=agc, agc_min_norm=agc_min_norm, warmup=warmup)
        super().__init__(params, defaults)

    def _init_state(self, params: list[torch.Tensor]) -> None:
        for p in params:
            state = self.state[p]
            if not state:
                state["step"] = torch.zeros((), dtype=torch.float32, device=p.device)
                state["nu"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["mu"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    @torch.no_grad()
    def step(self, closure=None):  # type: ignore[override]
        """Apply one update to every parameter that has a gradient."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            self._init_state(params)
            self._update_group(group, params)
        return loss

    def _update_group(self, group: dict, params: list[torch.Tensor]) -> None:
        grads = [p.grad for p in params]
        states = [self.state[p] for p in params]
        steps = [s["step"] for s in states]
        nus = [s["nu"] for s in states]
        mus = [s["mu"] for s in states]
        beta1, beta2 = group["beta1"], group["beta2"]

        if group["agc"] > 0.0:
            grad_norms = torch._foreach_norm(grads)
            param_norms = torch._foreach_norm(params)
            torch._foreach_clamp_min_(param_norms, group["agc_min_norm"])
            torch._foreach_mul_(param_norms, group["agc"])
            # factor = 1 / max(1, ||g|| / upper) = min(1, upper / ||g||)
            torch._foreach_add_(grad_norms, 1e-30)
            factors = torch._foreach_div(param_norms, grad_norms)
            torch._foreach_clamp_max_(factors, 1.0)
            grads = torch._foreach_mul(grads, factors)

        torch._foreach_add_(steps, 1.0)
        torch._foreach_mul_(nus, beta2)
        torch._foreach_addcmul_(nus, grads, grads, 1.0 - beta2)
        denom = torch._foreach_div(nus, _bias_corrections(beta2, steps))
        torch._foreach_sqrt_(denom)
        torch._foreach_add_(denom, group["eps"])
        normalised = torch._foreach_div(grads, denom)

        torch._foreach_mul_(mus, beta1)
        torch._foreach_add_(mus, normalised, alpha=1.0 - beta1)
        rates = torch._foreach_div([torch.full_like(s, -group["lr"]) for s in steps], _bias_corrections(beta1, steps))
        if group["warmup"] > 0:
            ramps = torch._foreach_div(steps, float(group["warmup"]))
            torch._foreach_clamp_max_(ramps, 1.0)
            torch._foreach_mul_(rates, ramps)
        torch._foreach_add_(params, torch._foreach_mul(mus, rates))


def _bias_corrections(beta: float, steps: list[torch.Tensor]) -> list[torch.Tensor]:
    """1 - beta ** step for each parameter's own step count."""
    powers = torch._foreach_pow(beta, steps)
    torch._foreach_neg_(powers)
    torch._foreach_add_(powers, 1.0)
    return powers
