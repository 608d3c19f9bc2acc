"""Lambda-returns, percentile return normalisation, free bits, the slow critic and the discrete policy."""

import torch
from gymnasium import spaces
from torch import nn

from sb3_dreamer.behavior import Actor, ReturnNormalizer, lambda_return, percentiles
from sb3_dreamer.presets import SIZES, DreamerConfig
from sb3_dreamer.world_model import RSSM


def test_lambda_return_hand_values():
    reward = torch.tensor([[0.0, 1.0, 2.0]])
    cont = torch.ones(1, 3)
    value = torch.tensor([[0.0, 10.0, 20.0]])
    # R_1 = r_2 + (1 - l) V_2 + l V_2 = 22; R_0 = r_1 + (1 - l) V_1 + l R_1 = 1 + 5 + 11 = 17
    torch.testing.assert_close(lambda_return(reward, cont, value, 0.5, 1.0), torch.tensor([[17.0, 22.0]]))


def test_lambda_return_stops_at_termination_and_discounts():
    reward = torch.tensor([[0.0, 1.0, 2.0]])
    cont = torch.tensor([[1.0, 0.0, 1.0]])  # the episode ends at step 1
    value = torch.tensor([[0.0, 10.0, 20.0]])
    ret = lambda_return(reward, cont, value, 0.5, 0.9)
    # R_0 = r_1 + 0.9 * c_1 * (...) = 1; R_1 = 2 + 0.9 * (0.5 * 20 + 0.5 * 20) = 20
    torch.testing.assert_close(ret, torch.tensor([[1.0, 20.0]]))


def test_lambda_return_per_step_lambda_bootstraps_truncation():
    reward = torch.zeros(1, 3)
    cont = torch.ones(1, 3)
    boot = torch.tensor([[0.0, 4.0, 8.0]])
    lam = torch.tensor([[0.5, 0.0, 0.5]])  # step 1 is the last of its episode: bootstrap fully
    torch.testing.assert_close(lambda_return(reward, cont, boot, lam, 1.0), torch.tensor([[4.0, 8.0]]))


def test_percentiles_match_torch_quantile():
    x = torch.randn(1000)
    got = torch.stack(percentiles(x, (0.05, 0.95)))
    torch.testing.assert_close(got, torch.quantile(x, torch.tensor([0.05, 0.95])))


def test_return_normalizer_ema_and_scale_floor():
    norm = ReturnNormalizer(rate=0.01, limit=1.0, low=5.0, high=95.0)
    returns = torch.arange(101.0)
    norm.update(returns)
    torch.testing.assert_close(norm.low, torch.tensor(0.05))
    torch.testing.assert_close(norm.high, torch.tensor(0.95))
    assert norm.scale() == 1.0  # p95 - p5 = 0.9 is below the floor max(1, S)
    fast = ReturnNormalizer(rate=1.0, limit=1.0, low=5.0, high=95.0)
    fast.update(returns)
    torch.testing.assert_close(fast.scale(), torch.tensor(90.0))


def test_free_bits_clip_kl_summed_over_latents():
    rssm = RSSM(SIZES["debug"], token_dim=4, action_dim=1, unimix=0.01)
    logits = torch.randn(2, 3, 8, 4)
    dyn, rep, _ = rssm.kl_losses(logits, logits, free_nats=1.0)
    assert torch.equal(dyn, torch.ones(2, 3)) and torch.equal(rep, torch.ones(2, 3))
    other = torch.zeros(2, 3, 8, 4)
    other[..., 0] = 20.0
    dyn, _, _ = rssm.kl_losses(other, torch.zeros(2, 3, 8, 4), free_nats=1.0)
    # Per latent KL(0.9925.. one-hot-ish || uniform) summed over the 8 latents is well above 1 nat.
    post = torch.log_softmax(other, -1).exp() * 0.99 + 0.0025
    per_latent = (post * (post.log() - torch.log(torch.tensor(0.25)))).sum(-1)
    torch.testing.assert_close(dyn, per_latent.sum(-1))


def test_discrete_policy_is_the_softmax_of_its_logits():
    # The official discrete policy is a plain categorical: no unimix floor under its probabilities.
    torch.manual_seed(0)
    actor = Actor(8, spaces.Discrete(3), SIZES["debug"], DreamerConfig())
    with torch.no_grad():
        actor.out.weight.mul_(1e3)  # far from uniform, where 1% unimix would show
    features = torch.randn(5, 8)
    probs = torch.softmax(actor.out(actor.mlp(features)), -1)
    assert probs.min() < 1e-3
    for action in range(3):
        onehot = nn.functional.one_hot(torch.full((5,), action), 3).float()
        logp, entropy = actor.log_prob_entropy(features, onehot)
        torch.testing.assert_close(logp.exp(), probs[:, action], rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(entropy, -(probs * probs.log()).sum(-1), rtol=1e-4, atol=1e-6)
