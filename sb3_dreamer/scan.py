"""The RSSM's posterior loop over a replayed sequence as one autograd node, with its backward by hand.

Autograd through a loop over time records every step's small matmuls and, in backward, computes
each weight's gradient once per step from a few rows (rank-8 updates for a batch of 8). Here the
forward loop runs without autograd and keeps what backward needs; backward walks time in reverse
computing only the gradients that carry through the recurrence, and then forms every weight's
gradient with one matmul over all steps' rows. The inputs that do not depend on the recurrence
(the action projection, the token half of the posterior's first layer) are computed for all steps
before the loop, by the caller, under autograd.

The maths is :meth:`sb3_dreamer.world_model.RSSM.observe_step`'s, step for step (block GRU,
grouped RMSNorm, unimix categorical, straight-through one-hot sample); the Gumbel noise of all
steps is drawn before the loop. ``tests/sb3_dreamer/test_scan.py`` checks outputs and gradients
against autograd through the per-step loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F

from sb3_dreamer.nn import block_matmul


class ScanWeights(NamedTuple):
    """The parameters the loop uses, in the layouts its matmuls want (``x @ w``)."""

    deter_w: torch.Tensor  # (D, H)
    deter_b: torch.Tensor
    deter_scale: torch.Tensor
    stoch_w: torch.Tensor  # (S*C, H)
    stoch_b: torch.Tensor
    stoch_scale: torch.Tensor
    hidden_deter_w: torch.Tensor  # (G, D/G, D/G): each block's own deter slice
    hidden_shared_w: torch.Tensor  # (3H, D): the projected inputs, shared by all blocks
    hidden_b: torch.Tensor
    hidden_scale: torch.Tensor
    gates_w: torch.Tensor  # (G, D/G, 3D/G)
    gates_b: torch.Tensor
    post_w: torch.Tensor  # (D, H): the deter half of the posterior's first layer
    post_scale: torch.Tensor
    out_w: torch.Tensor  # (H, S*C)
    out_b: torch.Tensor


@dataclass(frozen=True)
class ScanShape:
    """What the loop needs besides tensors: latent shape, blocks, RMSNorm epsilons and unimix."""

    stoch: int
    classes: int
    blocks: int
    in_eps: float
    hidden_eps: float
    post_eps: float
    unimix: float


def _silu_grad(a: torch.Tensor) -> torch.Tensor:
    s = torch.sigmoid(a)
    return s * (1.0 + a * (1.0 - s))


def _rms_backward(x: torch.Tensor, scale: torch.Tensor, eps: float, grad_out_pre_silu: torch.Tensor):
    """Through ``silu(rms_norm(x) * scale)``: the gradient of ``x`` and this step's part of the
    scale's, given the gradient of the SiLU's output."""
    rinv = torch.rsqrt(x.square().mean(-1, keepdim=True) + eps)
    n = x * rinv
    grad_a = grad_out_pre_silu * _silu_grad(n * scale)
    grad_n = grad_a * scale
    grad_x = rinv * (grad_n - n * (grad_n * n).mean(-1, keepdim=True))
    return grad_x, (grad_a * n).sum(0)


def forward_step(h: torch.Tensor, z: torch.Tensor, action_x: torch.Tensor, token_x: torch.Tensor,
                 gumbel: torch.Tensor | None, w: ScanWeights, shape: ScanShape):
    """One posterior step from the masked state ``h`` (N, D), ``z`` (N, S*C); returns the next
    deter, the one-hot sample, the logits, and the intermediates backward reads."""
    n, hidden = h.shape[0], w.deter_b.shape[0]
    u_deter = torch.addmm(w.deter_b, h, w.deter_w)
    u_stoch = torch.addmm(w.stoch_b, z, w.stoch_w)
    x_deter = F.silu(F.rms_norm(u_deter, (hidden,), w.deter_scale, shape.in_eps))
    x_stoch = F.silu(F.rms_norm(u_stoch, (hidden,), w.stoch_scale, shape.in_eps))
    x = torch.cat([x_deter, x_stoch, action_x], -1)
    v = block_matmul(h, w.hidden_deter_w) + torch.addmm(w.hidden_b, x, w.hidden_shared_w)
    a_hidden = F.silu(F.rms_norm(v, v.shape[-1:], w.hidden_scale, shape.hidden_eps))
    gates = (block_matmul(a_hidden, w.gates_w) + w.gates_b).reshape(n, shape.blocks, 3, -1)
    reset, cand, update = (gates[:, :, i].reshape(n, -1) for i in range(3))
    reset = torch.sigmoid(reset)
    cand_in = cand
    cand = torch.tanh(reset * cand_in)
    update = torch.sigmoid(update - 1.0)
    h_next = torch.lerp(h, cand, update)
    p1 = torch.addmm(token_x, h_next, w.post_w)
    p2 = F.silu(F.rms_norm(p1, (hidden,), w.post_scale, shape.post_eps))
    logits = torch.addmm(w.out_b, p2, w.out_w)
    probs = torch.softmax(logits.reshape(n, shape.stoch, shape.classes), -1)
    if shape.unimix > 0.0:
        probs = (1.0 - shape.unimix) * probs + shape.unimix / shape.classes
    log_probs = torch.log(probs)
    scores = log_probs if gumbel is None else log_probs + gumbel
    z_next = F.one_hot(scores.argmax(-1), shape.classes).to(h.dtype).reshape(n, -1)
    return h_next, z_next, logits, (u_deter, u_stoch, x, v, a_hidden, reset, cand_in, cand, update, p1, p2)


def backward_step(grad_h_next: torch.Tensor, grad_z_next: torch.Tensor, grad_logits: torch.Tensor,
                  h: torch.Tensor, h_next: torch.Tensor, logits: torch.Tensor, saved: tuple, w: ScanWeights,
                  shape: ScanShape):
    """One step of backward: from the gradients of the step's outputs to those of its state inputs,
    plus the per-step gradients that the weight gradients are formed from."""
    u_deter, u_stoch, _, v, _, reset, cand_in, cand, update, p1, _ = saved
    n, hidden = h.shape[0], w.deter_b.shape[0]
    # z_next = hard + p - p.detach() with p = (1 - unimix) softmax(logits) + unimix / C.
    probs = torch.softmax(logits.reshape(n, shape.stoch, shape.classes), -1)
    grad_probs = (1.0 - shape.unimix) * grad_z_next.reshape(probs.shape)
    grad_softmax = probs * (grad_probs - (probs * grad_probs).sum(-1, keepdim=True))
    grad_logits = grad_logits + grad_softmax.reshape(n, -1)
    grad_p1, grad_post_scale = _rms_backward(p1, w.post_scale, shape.post_eps, grad_logits @ w.out_w.t())
    grad_h_next = grad_h_next + grad_p1 @ w.post_w.t()
    # h_next = h + update * (cand - h)
    grad_h = grad_h_next * (1.0 - update)
    grad_cand = grad_h_next * update
    grad_update = grad_h_next * (cand - h) * update * (1.0 - update)
    grad_pre = grad_cand * (1.0 - cand.square())
    grad_reset = grad_pre * cand_in * reset * (1.0 - reset)
    grad_cand_in = grad_pre * reset
    per_block = h.shape[1] // shape.blocks
    grad_gates = torch.stack([g.reshape(n, shape.blocks, per_block) for g in (grad_reset, grad_cand_in, grad_update)],
                             2).reshape(n, -1)
    grad_a_hidden = block_matmul(grad_gates, w.gates_w.transpose(1, 2))
    grad_v, grad_hidden_scale = _rms_backward(v, w.hidden_scale, shape.hidden_eps, grad_a_hidden)
    grad_h = grad_h + block_matmul(grad_v, w.hidden_deter_w.transpose(1, 2))
    grad_x = grad_v @ w.hidden_shared_w.t()
    grad_x_deter, grad_x_stoch, grad_action_x = grad_x.split(hidden, -1)
    grad_u_deter, grad_deter_scale = _rms_backward(u_deter, w.deter_scale, shape.in_eps, grad_x_deter)
    grad_u_stoch, grad_stoch_scale = _rms_backward(u_stoch, w.stoch_scale, shape.in_eps, grad_x_stoch)
    grad_h = grad_h + grad_u_deter @ w.deter_w.t()
    grad_z = grad_u_stoch @ w.stoch_w.t()
    scales = (grad_deter_scale, grad_stoch_scale, grad_hidden_scale, grad_post_scale)
    return grad_h, grad_z, grad_action_x, grad_p1, (grad_u_deter, grad_u_stoch, grad_v, grad_gates, grad_logits), scales


class ScanSteps(NamedTuple):
    """The per-step functions the loop calls: :func:`forward_step` and :func:`backward_step`,
    compiled or not."""

    forward: object = forward_step
    backward: object = backward_step

    @classmethod
    def compiled(cls) -> ScanSteps:
        return cls(torch.compile(forward_step, dynamic=False), torch.compile(backward_step, dynamic=False))


def scan_weights(params: tuple[torch.Tensor, ...], deter: int, blocks: int) -> ScanWeights:
    """``ScanWeights`` from the parameters in ``RSSM.scan_parameters`` order (their own layouts)."""
    (deter_w, deter_b, deter_scale, stoch_w, stoch_b, stoch_scale, hidden_w, hidden_b, hidden_scale,
     gates_w, gates_b, post_w, post_scale, out_w, out_b) = params
    per_block = deter // blocks
    shared = hidden_w[:, per_block:].transpose(0, 1).reshape(-1, deter)
    return ScanWeights(deter_w.t(), deter_b, deter_scale, stoch_w.t(), stoch_b, stoch_scale,
                       hidden_w[:, :per_block], shared, hidden_b, hidden_scale, gates_w, gates_b,
                       post_w[:, :deter].t(), post_scale, out_w.t(), out_b)


def _block_weight_grad(x: torch.Tensor, grad_y: torch.Tensor, blocks: int) -> torch.Tensor:
    """The gradient of ``block_matmul``'s (G, i, o) weight from all rows of its input and output grad."""
    rows = x.shape[0]
    return torch.bmm(x.reshape(rows, blocks, -1).permute(1, 2, 0), grad_y.reshape(rows, blocks, -1).transpose(0, 1))


class ObserveScan(torch.autograd.Function):
    """``apply(shape, steps, h0, z0, keep, action_x, token_x, gumbel, *params)`` -> deter (T, N, D),
    one-hot stoch (T, N, S*C) and posterior logits (T, N, S*C), time-major.

    ``keep`` (T, N, 1) is 0 where a step starts an episode (the state and action before it are
    zeroed), ``action_x`` (T, N, H) the action projection of the masked previous actions,
    ``token_x`` (T, N, H) the token half of the posterior's first layer with its bias, ``gumbel``
    (T, N, S, C) the sampling noise or None for the mode; ``params`` as ``RSSM.scan_parameters``.
    """

    @staticmethod
    def forward(ctx, shape: ScanShape, steps: ScanSteps, h0: torch.Tensor, z0: torch.Tensor, keep: torch.Tensor,
                action_x: torch.Tensor, token_x: torch.Tensor, gumbel: torch.Tensor | None, *params: torch.Tensor):
        w = scan_weights(params, h0.shape[-1], shape.blocks)
        h, z = h0, z0
        inputs, outputs, logits, saved = [], [], [], []
        for t in range(keep.shape[0]):
            h, z = h * keep[t], z * keep[t]
            inputs.append((h, z))
            h, z, logit, inner = steps.forward(h, z, action_x[t], token_x[t], None if gumbel is None else gumbel[t],
                                               w, shape)
            outputs.append((h, z))
            logits.append(logit)
            saved.append(inner)
        deter = torch.stack([o[0] for o in outputs])
        stoch = torch.stack([o[1] for o in outputs])
        logits = torch.stack(logits)
        ctx.shape, ctx.steps, ctx.weights, ctx.inputs, ctx.saved = shape, steps, w, inputs, saved
        ctx.save_for_backward(keep, deter, logits, *params)
        return deter, stoch, logits

    @staticmethod
    def backward(ctx, grad_deter: torch.Tensor | None, grad_stoch: torch.Tensor | None,
                 grad_logits: torch.Tensor | None):
        keep, deter, logits, *params = ctx.saved_tensors
        shape, steps, w = ctx.shape, ctx.steps, ctx.weights
        grad_deter = torch.zeros_like(deter) if grad_deter is None else grad_deter
        grad_stoch = torch.zeros_like(logits) if grad_stoch is None else grad_stoch
        grad_logits = torch.zeros_like(logits) if grad_logits is None else grad_logits
        carry_h = carry_z = None
        grad_action_x, grad_token_x, per_step, scales = [], [], [], []
        for t in reversed(range(keep.shape[0])):
            g_h = grad_deter[t] if carry_h is None else grad_deter[t] + carry_h
            g_z = grad_stoch[t] if carry_z is None else grad_stoch[t] + carry_z
            h_in, _ = ctx.inputs[t]
            g_h, g_z, g_action, g_token, inner, scale = steps.backward(g_h, g_z, grad_logits[t], h_in, deter[t],
                                                                      logits[t], ctx.saved[t], w, shape)
            carry_h, carry_z = keep[t] * g_h, keep[t] * g_z
            grad_action_x.append(g_action)
            grad_token_x.append(g_token)
            per_step.append(inner)
            scales.append(scale)
        # Rows of all steps in time order, for the weight gradients.
        g_u_deter, g_u_stoch, g_v, g_gates, g_logits = (torch.cat([p[i] for p in per_step[::-1]]) for i in range(5))
        s_deter, s_stoch, s_hidden, s_post = (torch.stack([s[i] for s in scales]).sum(0) for i in range(4))
        h_in = torch.cat([i[0] for i in ctx.inputs])
        z_in = torch.cat([i[1] for i in ctx.inputs])
        x, a_hidden, p2 = (torch.cat([inner[i] for inner in ctx.saved]) for i in (2, 4, 10))
        h_out = deter.reshape(-1, deter.shape[-1])
        blocks = shape.blocks
        hidden_grad = torch.cat([_block_weight_grad(h_in, g_v, blocks),
                                 (x.t() @ g_v).reshape(x.shape[1], blocks, -1).transpose(0, 1)], 1)
        grad_token_x = torch.stack(grad_token_x[::-1])
        g_p1 = grad_token_x.reshape(-1, grad_token_x.shape[-1])
        post_grad = torch.zeros_like(params[11])
        post_grad[:, :deter.shape[-1]] = g_p1.t() @ h_out
        param_grads = (g_u_deter.t() @ h_in, g_u_deter.sum(0), s_deter,
                       g_u_stoch.t() @ z_in, g_u_stoch.sum(0), s_stoch,
                       hidden_grad, g_v.sum(0), s_hidden,
                       _block_weight_grad(a_hidden, g_gates, blocks), g_gates.sum(0),
                       post_grad, s_post,
                       g_logits.t() @ p2, g_logits.sum(0))
        needed = ctx.needs_input_grad[8:]
        param_grads = tuple(g if need else None for g, need in zip(param_grads, needed))
        return (None, None, carry_h, carry_z, None, torch.stack(grad_action_x[::-1]), grad_token_x, None,
                *param_grads)
