"""LaProp with adaptive gradient clipping, DreamerV3's single optimiser.

Per parameter tensor: clip the gradient to ``agc * max(1e-3, ||param||)`` in norm, divide by the
bias-corrected RMS of past gradients (``beta2``), then take bias-corrected momentum (``beta1``)
of that normalised gradient (LaProp: momentum after normalisation, unlike Adam), and step with a
learning rate that ramps linearly from 0 over ``warmup`` updates.

The step counter is a tensor on the parameters' device and no operation reads a value back, so
:meth:`LaProp.step` never synchronises with the host and can be captured in a CUDA graph. When every
tensor of a group has a gradient (the usual case) the group's moments live in two flat buffers
whose slices are the per-tensor state, and the update past the clipping runs as a handful of
element-wise kernels over all of them at once instead of one ``torch._foreach`` call per operation.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import torch


@dataclass
class _FlatMoments:
    """A group's moments as flat buffers; ``views`` are the per-tensor state entries they back."""

    params: list[torch.Tensor]
    step: torch.Tensor
    nu: torch.Tensor
    mu: torch.Tensor
    nu_views: list[torch.Tensor]
    sizes: list[int]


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
        self._flat: dict[int, _FlatMoments] = {}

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
        for index, group in enumerate(self.param_groups):
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            flat = self._flat_moments(index, params) if len(params) == len(group["params"]) else None
            if flat is None:
                self._init_state(params)
                self._update_group(group, params)
            else:
                self._update_flat(group, flat)
        return loss

    def _flat_moments(self, index: int, params: list[torch.Tensor]) -> _FlatMoments | None:
        """Group ``index``'s flat moments, (re)built when its state tensors are not their slices
        (first step, a loaded or carried state); None when the tensors cannot share them (mixed
        dtypes or devices, or step counts that differ)."""
        flat = self._flat.get(index)
        if flat is not None and len(flat.params) == len(params) and all(
                p is q and self.state[p].get("nu") is v for p, q, v in zip(params, flat.params, flat.nu_views)):
            return flat
        if len({(p.dtype, p.device) for p in params}) != 1:
            return None
        states = [self.state[p] for p in params]
        steps = {float(s["step"]) for s in states if s} | ({0.0} if not all(states) else set())
        if len(steps) != 1:
            return None
        sizes = [p.numel() for p in params]
        nu = torch.cat([s["nu"].reshape(-1) if s else torch.zeros_like(p).reshape(-1) for s, p in zip(states, params)])
        mu = torch.cat([s["mu"].reshape(-1) if s else torch.zeros_like(p).reshape(-1) for s, p in zip(states, params)])
        step = torch.full((), steps.pop(), dtype=torch.float32, device=params[0].device)
        nu_views = [v.view_as(p) for v, p in zip(nu.split(sizes), params)]
        for p, nu_view, mu_view in zip(params, nu_views, mu.split(sizes)):
            self.state[p] = {"step": step, "nu": nu_view, "mu": mu_view.view_as(p)}
        flat = self._flat[index] = _FlatMoments(list(params), step, nu, mu, nu_views, sizes)
        return flat

    def _update_flat(self, group: dict, flat: _FlatMoments) -> None:
        """:meth:`_update_group`'s maths over the flat moments: the same operations in the same order."""
        params, beta1, beta2 = flat.params, group["beta1"], group["beta2"]
        grad = torch.cat([p.grad.reshape(-1) for p in params])
        if group["agc"] > 0.0:
            grads = list(grad.split(flat.sizes))
            torch._foreach_mul_(grads, _clip_factors(group, grads, params))
        flat.step.add_(1.0)
        flat.nu.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        denom = (flat.nu / (1.0 - torch.pow(beta2, flat.step))).sqrt_().add_(group["eps"])
        flat.mu.mul_(beta1).add_(grad / denom, alpha=1.0 - beta1)
        rate = -group["lr"] / (1.0 - torch.pow(beta1, flat.step))
        if group["warmup"] > 0:
            rate = rate * torch.clamp(flat.step / float(group["warmup"]), max=1.0)
        update = flat.mu * rate
        torch._foreach_add_(params, [u.view_as(p) for u, p in zip(update.split(flat.sizes), params)])

    def _update_group(self, group: dict, params: list[torch.Tensor]) -> None:
        grads = [p.grad for p in params]
        states = [self.state[p] for p in params]
        steps = [s["step"] for s in states]
        nus = [s["nu"] for s in states]
        mus = [s["mu"] for s in states]
        beta1, beta2 = group["beta1"], group["beta2"]

        if group["agc"] > 0.0:
            grads = torch._foreach_mul(grads, _clip_factors(group, grads, params))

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


def _clip_factors(group: dict, grads: list[torch.Tensor], params: list[torch.Tensor]) -> list[torch.Tensor]:
    """Adaptive gradient clipping's factor per tensor: min(1, agc * max(min_norm, ||p||) / ||g||),
    that is 1 / max(1, ||g|| / upper)."""
    grad_norms = torch._foreach_norm(grads)
    param_norms = torch._foreach_norm(params)
    torch._foreach_clamp_min_(param_norms, group["agc_min_norm"])
    torch._foreach_mul_(param_norms, group["agc"])
    torch._foreach_add_(grad_norms, 1e-30)
    factors = torch._foreach_div(param_norms, grad_norms)
    torch._foreach_clamp_max_(factors, 1.0)
    return factors


def _bias_corrections(beta: float, steps: list[torch.Tensor]) -> list[torch.Tensor]:
    """1 - beta ** step for each parameter's own step count."""
    powers = torch._foreach_pow(beta, steps)
    torch._foreach_neg_(powers)
    torch._foreach_add_(powers, 1.0)
    return powers
