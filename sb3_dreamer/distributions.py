"""Output distributions of DreamerV3, written as plain tensor math.

Nothing here uses ``torch.distributions``: its argument validation synchronises with the host,
which would break CUDA-graph capture of the update. Every function works on the last axis and
keeps the leading (batch, time, ...) axes.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def symlog(x: torch.Tensor) -> torch.Tensor:
    """sign(x) * log(1 + |x|): compresses large magnitudes, identity-like near zero."""
    return torch.sign(x) * torch.log1p(torch.abs(x))


def symexp(x: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`symlog`."""
    return torch.sign(x) * torch.expm1(torch.abs(x))


def symexp_bins(num_bins: int = 255, limit: float = 20.0) -> torch.Tensor:
    """An odd number of bin centres spaced evenly in symlog space, exactly symmetric around zero."""
    if num_bins < 3 or num_bins % 2 == 0:
        raise ValueError(f"num_bins must be odd and at least 3, got {num_bins}")
    half = symexp(torch.linspace(-limit, 0.0, (num_bins - 1) // 2 + 1, dtype=torch.float64))
    return torch.cat([half, -half[:-1].flip(0)]).float()


def twohot_encode(x: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Spread each scalar over its two neighbouring bins, weighted by closeness (sums to one)."""
    x = x.clamp(bins[0], bins[-1])
    above = torch.searchsorted(bins, x.detach().contiguous(), right=True).clamp(1, len(bins) - 1)
    below = above - 1
    lo, hi = bins[below], bins[above]
    weight_hi = ((x - lo) / (hi - lo)).clamp(0.0, 1.0)
    target = torch.zeros(*x.shape, len(bins), dtype=x.dtype, device=x.device)
    target.scatter_(-1, below.unsqueeze(-1), (1.0 - weight_hi).unsqueeze(-1))
    target.scatter_add_(-1, above.unsqueeze(-1), weight_hi.unsqueeze(-1))
    return target


def twohot_mean(logits: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Expected value of a two-hot categorical over the symmetric ``bins`` of :func:`symexp_bins`.

    Each bin is first added to its mirror image, b * (p_pos - p_neg) in effect, and only then are
    the pairs summed. The outer bins reach +-5e8, so summing each half on its own would cancel
    catastrophically in float32; pairing keeps the mean exact to float32 precision and makes a
    uniform distribution (a zero-initialised head) predict exactly zero.
    """
    probs = torch.softmax(logits.float(), -1)
    mid = len(bins) // 2
    weighted = probs * bins
    pairs = weighted[..., :mid].flip(-1) + weighted[..., mid + 1 :]
    return pairs.sum(-1) + weighted[..., mid]


def twohot_loss(logits: torch.Tensor, target: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the two-hot encoded ``target`` under ``logits``."""
    return -(twohot_encode(target.float(), bins) * F.log_softmax(logits.float(), -1)).sum(-1)


def unimix_logits(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """Log-probabilities of a categorical mixed with ``unimix`` of the uniform distribution."""
    probs = torch.softmax(logits.float(), -1)
    if unimix > 0.0:
        probs = (1.0 - unimix) * probs + unimix / probs.shape[-1]
    return torch.log(probs)


def gumbel(uniform: torch.Tensor) -> torch.Tensor:
    """Gumbel noise -log(-log(u)) from uniform ``u`` in (0, 1] (clamped away from 0)."""
    return -torch.log(-torch.log(uniform.clamp(1e-20, 1.0)))


def sample_onehot(log_probs: torch.Tensor, uniform: torch.Tensor | None = None) -> torch.Tensor:
    """One-hot sample with straight-through gradients (Gumbel-max, no host sync); ``uniform``
    (the shape of ``log_probs``, in (0, 1]) is the noise, drawn here when None. Without autograd
    the straight-through terms are left out: they add nothing but rounding to the one-hot."""
    if uniform is None:
        uniform = torch.rand_like(log_probs)
    index = torch.argmax(log_probs + gumbel(uniform), -1)
    hard = F.one_hot(index, log_probs.shape[-1]).to(log_probs.dtype)
    if not torch.is_grad_enabled():
        return hard
    probs = log_probs.exp()
    return hard + probs - probs.detach()


def mode_onehot(log_probs: torch.Tensor) -> torch.Tensor:
    """The most likely class as a one-hot vector, with straight-through gradients."""
    hard = F.one_hot(torch.argmax(log_probs, -1), log_probs.shape[-1]).to(log_probs.dtype)
    probs = log_probs.exp()
    return hard + probs - probs.detach()


def categorical_kl(log_p: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of categoricals given as log-probabilities, over the last axis."""
    return (log_p.exp() * (log_p - log_q)).sum(-1)


def categorical_entropy(log_p: torch.Tensor) -> torch.Tensor:
    """Entropy of a categorical given as log-probabilities, over the last axis."""
    return -(log_p.exp() * log_p).sum(-1)


def bounded_normal_params(
    mean_raw: torch.Tensor, std_raw: torch.Tensor, min_std: float, max_std: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """DreamerV3's continuous policy: mean tanh(m), std in [min_std, max_std] via a shifted sigmoid."""
    std = (max_std - min_std) * torch.sigmoid(std_raw.float() + 2.0) + min_std
    return torch.tanh(mean_raw.float()), std


def normal_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Log-density of a diagonal Gaussian, summed over the last axis."""
    z = (x - mean) / std
    return (-0.5 * z.square() - torch.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)


def normal_kl(mean: torch.Tensor, std: torch.Tensor, mean0: torch.Tensor, std0: torch.Tensor) -> torch.Tensor:
    """KL(N(mean, std) || N(mean0, std0)) of diagonal Gaussians, summed over the last axis."""
    return (torch.log(std0 / std) + (std.square() + (mean - mean0).square()) / (2.0 * std0.square()) - 0.5).sum(-1)


def normal_entropy(std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last axis."""
    return (torch.log(std) + 0.5 * (1.0 + math.log(2 * math.pi))).sum(-1)


def bernoulli_nll(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood of a (possibly soft) binary target under Bernoulli logits."""
    return F.binary_cross_entropy_with_logits(logits.float(), target.float(), reduction="none")
