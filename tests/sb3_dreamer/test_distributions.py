"""Hand-computed checks of the distribution math."""

import math

import pytest
import torch

from sb3_dreamer.distributions import (
    categorical_kl,
    sample_onehot,
    symexp,
    symexp_bins,
    symlog,
    twohot_encode,
    twohot_loss,
    twohot_mean,
    unimix_logits,
)

BINS = torch.tensor([-2.0, -1.0, 0.0, 1.0, 2.0])


def test_symlog_symexp_values():
    x = torch.tensor([0.0, math.e - 1.0, -(math.e**2 - 1.0)])
    torch.testing.assert_close(symlog(x), torch.tensor([0.0, 1.0, -2.0]))
    torch.testing.assert_close(symexp(torch.tensor([0.0, 1.0, -2.0])), x)
    y = torch.linspace(-1e4, 1e4, 101)
    torch.testing.assert_close(symexp(symlog(y)), y, rtol=1e-5, atol=1e-3)


def test_symexp_bins_symmetric_and_odd():
    bins = symexp_bins(255)
    assert len(bins) == 255 and bins[127] == 0.0
    torch.testing.assert_close(bins, -bins.flip(0), rtol=0, atol=0)
    torch.testing.assert_close(bins[-1], symexp(torch.tensor(20.0)))
    with pytest.raises(ValueError, match="odd"):
        symexp_bins(256)


def test_twohot_encode_hand_values():
    target = twohot_encode(torch.tensor([0.25, -1.5, 5.0]), BINS)
    expected = torch.tensor([
        [0.0, 0.0, 0.75, 0.25, 0.0],
        [0.5, 0.5, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0],  # beyond the last bin: clamped to it
    ])
    torch.testing.assert_close(target, expected)


def test_twohot_decode_and_loss():
    target = twohot_encode(torch.tensor([0.25, -1.5]), BINS)
    logits = torch.log(target.clamp_min(1e-12))
    torch.testing.assert_close(twohot_mean(logits, BINS), torch.tensor([0.25, -1.5]), atol=1e-6, rtol=0)
    # Uniform logits over symmetric bins predict exactly zero (zero-initialised heads).
    assert twohot_mean(torch.zeros(3, 255), symexp_bins(255)).abs().max() == 0.0
    # Cross-entropy of the two-hot target: -(0.75 log p2 + 0.25 log p3) under uniform logits = log 5.
    torch.testing.assert_close(twohot_loss(torch.zeros(1, 5), torch.tensor([0.25]), BINS), torch.tensor([math.log(5)]))


def test_unimix_mixes_one_percent_uniform():
    log_probs = unimix_logits(torch.tensor([[0.0, -1e4]]), 0.01)
    torch.testing.assert_close(log_probs.exp(), torch.tensor([[0.995, 0.005]]))


def test_straight_through_onehot():
    logits = torch.tensor([[2.0, 0.0, -1.0]], requires_grad=True)
    sample = sample_onehot(torch.log_softmax(logits, -1))
    assert sample.sum() == 1.0 and set(sample.detach().flatten().tolist()) <= {0.0, 1.0}
    weights = torch.tensor([1.0, 2.0, 3.0])
    (sample * weights).sum().backward()
    # Straight-through: the gradient is the softmax's, as if the sample were the probabilities.
    probs = torch.softmax(logits.detach(), -1)
    torch.testing.assert_close(logits.grad, probs * (weights - (probs * weights).sum()))


def test_categorical_kl_hand_value():
    p = torch.log(torch.tensor([0.5, 0.5]))
    q = torch.log(torch.tensor([0.25, 0.75]))
    expected = 0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75)
    torch.testing.assert_close(categorical_kl(p, q), torch.tensor(expected))


def test_twohot_mean_is_exact_for_small_values_despite_huge_outer_bins():
    bins = symexp_bins(31)  # outer bins +-4.9e8: summing each half separately loses everything
    for value in (0.3, -1.7, 12.5):
        logits = torch.log(twohot_encode(torch.tensor([value]), bins).clamp_min(1e-30))
        logits = torch.logaddexp(logits, torch.full_like(logits, -3.0))  # some mass on every bin
        probs = torch.softmax(logits, -1).double()
        expected = (probs * bins.double()).sum(-1)
        torch.testing.assert_close(twohot_mean(logits, bins).double(), expected, atol=1e-2, rtol=1e-4)
