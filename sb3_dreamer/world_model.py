"""The DreamerV3 world model: encoder, RSSM (sequence model, dynamics prior, posterior), decoder,
reward and continue heads, and their losses.

The parts carry the paper's names so that adaptation can freeze them by name:
``encoder`` (x_t -> tokens), ``rssm.sequence_model`` (h_t = f(h_{t-1}, z_{t-1}, a_{t-1})),
``rssm.dynamics_predictor`` (prior p(z_t | h_t)), ``rssm.posterior`` (q(z_t | h_t, x_t) with the
encoder), ``decoder`` (p(x_t | h_t, z_t)), ``reward_head`` and ``continue_head``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from sb3_dreamer.distributions import (
    bernoulli_nll,
    categorical_entropy,
    categorical_kl,
    mode_onehot,
    sample_onehot,
    symexp_bins,
    symlog,
    twohot_loss,
    twohot_mean,
    unimix_logits,
)
from sb3_dreamer.nn import MLP, BlockLinear, Linear, NormLinear, RMSNorm
from sb3_dreamer.presets import DreamerConfig, ModelSize


@dataclass
class Latent:
    """An RSSM state: deterministic ``deter`` (..., D) and one-hot stochastic ``stoch`` (..., S, C)."""

    deter: torch.Tensor
    stoch: torch.Tensor

    def features(self) -> torch.Tensor:
        """The input of every head: [flattened stoch, deter]."""
        return torch.cat([self.stoch.flatten(-2), self.deter], -1)

    def detach(self) -> "Latent":
        return Latent(self.deter.detach(), self.stoch.detach())


class SequenceModel(nn.Module):
    """h_t = f(h_{t-1}, z_{t-1}, a_{t-1}): the 2025 block GRU with separate input projections."""

    def __init__(self, size: ModelSize, action_dim: int) -> None:
        super().__init__()
        self.blocks = size.blocks
        self.deter = size.deter
        self.deter_in = NormLinear(size.deter, size.hidden)
        self.stoch_in = NormLinear(size.stoch * size.classes, size.hidden)
        self.action_in = NormLinear(action_dim, size.hidden)
        block_in = size.deter + 3 * size.hidden * size.blocks
        self.hidden = BlockLinear(block_in, size.deter, size.blocks)
        self.hidden_norm = RMSNorm(size.deter)
        self.gates = BlockLinear(size.deter, 3 * size.deter, size.blocks)

    def forward(self, deter: torch.Tensor, stoch: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        g = self.blocks
        action = action / torch.clamp(action.abs(), min=1.0).detach()
        inputs = torch.cat([self.deter_in(deter), self.stoch_in(stoch.flatten(-2)), self.action_in(action)], -1)
        lead = deter.shape[:-1]
        per_block = torch.cat(
            [deter.reshape(*lead, g, -1), inputs.unsqueeze(-2).expand(*lead, g, inputs.shape[-1])], -1
        )
        x = nn.functional.silu(self.hidden_norm(self.hidden(per_block.reshape(*lead, -1))))
        gates = self.gates(x).reshape(*lead, g, 3, -1)
        reset, cand, update = (gates[..., i, :].reshape(*lead, -1) for i in range(3))
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * deter


class LatentHead(nn.Module):
    """MLP + linear output of ``stoch x classes`` logits (prior or posterior)."""

    def __init__(self, in_features: int, size: ModelSize, layers: int) -> None:
        super().__init__()
        self.shape = (size.stoch, size.classes)
        self.mlp = MLP(in_features, size.hidden, layers)
        self.out = Linear(size.hidden, size.stoch * size.classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.mlp(x)).reshape(*x.shape[:-1], *self.shape)


class RSSM(nn.Module):
    """Recurrent state-space model: the sequence model plus prior and posterior latent heads."""

    def __init__(self, size: ModelSize, token_dim: int, action_dim: int, unimix: float) -> None:
        super().__init__()
        self.size = size
        self.unimix = unimix
        self.sequence_model = SequenceModel(size, action_dim)
        self.dynamics_predictor = LatentHead(size.deter, size, layers=2)
        self.posterior = LatentHead(size.deter + token_dim, size, layers=1)

    def initial(self, batch: int, device: torch.device, dtype: torch.dtype = torch.float32) -> Latent:
        return Latent(
            torch.zeros(batch, self.size.deter, device=device, dtype=dtype),
            torch.zeros(batch, self.size.stoch, self.size.classes, device=device, dtype=dtype),
        )

    def log_probs(self, logits: torch.Tensor) -> torch.Tensor:
        return unimix_logits(logits, self.unimix)

    def observe_step(
        self, state: Latent, prev_action: torch.Tensor, tokens: torch.Tensor, is_first: torch.Tensor, sample: bool = True
    ) -> tuple[Latent, torch.Tensor]:
        """One posterior step; ``is_first`` rows start from the zero state and zero action."""
        keep = (~is_first).to(tokens.dtype).unsqueeze(-1)
        deter = self.sequence_model(state.deter * keep, state.stoch * keep.unsqueeze(-1), prev_action * keep)
        logits = self.posterior(torch.cat([deter, tokens], -1))
        log_probs = self.log_probs(logits)
        stoch = sample_onehot(log_probs) if sample else mode_onehot(log_probs)
        return Latent(deter, stoch.to(deter.dtype)), logits

    def observe(
        self, state: Latent, prev_actions: torch.Tensor, tokens: torch.Tensor, is_first: torch.Tensor
    ) -> tuple[Latent, torch.Tensor]:
        """Posterior states and logits over (B, T) sequences."""
        deters, stochs, logits = [], [], []
        for t in range(tokens.shape[1]):
            state, logit = self.observe_step(state, prev_actions[:, t], tokens[:, t], is_first[:, t])
            deters.append(state.deter)
            stochs.append(state.stoch)
            logits.append(logit)
        return Latent(torch.stack(deters, 1), torch.stack(stochs, 1)), torch.stack(logits, 1)

    def imagine_step(self, state: Latent, action: torch.Tensor) -> Latent:
        """One prior step: advance the sequence model and sample z from the dynamics predictor."""
        deter = self.sequence_model(state.deter, state.stoch, action)
        stoch = sample_onehot(self.log_probs(self.dynamics_predictor(deter)))
        return Latent(deter, stoch.to(deter.dtype))

    def kl_losses(self, post_logits: torch.Tensor, prior_logits: torch.Tensor, free_nats: float):
        """Dynamics and representation KL, summed over latents, each clipped below at ``free_nats``."""
        post, prior = self.log_probs(post_logits), self.log_probs(prior_logits)
        dyn = categorical_kl(post.detach(), prior).sum(-1)
        rep = categorical_kl(post, prior.detach()).sum(-1)
        metrics = {
            "kl": dyn.detach().mean(),
            "prior_entropy": categorical_entropy(prior).sum(-1).detach().mean(),
            "post_entropy": categorical_entropy(post).sum(-1).detach().mean(),
        }
        return torch.clamp(dyn, min=free_nats), torch.clamp(rep, min=free_nats), metrics


class Encoder(nn.Module):
    """Symlog-squashed vector observations -> tokens through an MLP."""

    def __init__(self, obs_dims: dict[str, int], size: ModelSize) -> None:
        super().__init__()
        self.keys = list(obs_dims)
        self.mlp = MLP(sum(obs_dims.values()), size.units, size.encoder_layers)
        self.out_features = self.mlp.out_features

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.mlp(symlog(torch.cat([obs[k] for k in self.keys], -1)))


class Decoder(nn.Module):
    """Latent features -> per-key predictions of symlog(observation), trained with MSE."""

    def __init__(self, obs_dims: dict[str, int], feat_dim: int, size: ModelSize) -> None:
        super().__init__()
        self.obs_dims = dict(obs_dims)
        self.mlp = MLP(feat_dim, size.units, size.decoder_layers)
        self.out = Linear(size.units, sum(obs_dims.values()))

    def forward(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        return dict(zip(self.obs_dims, self.out(self.mlp(features)).split(list(self.obs_dims.values()), -1)))

    def loss(self, features: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Sum over keys and dimensions of the squared error in symlog space."""
        preds = self(features)
        return sum((preds[k].float() - symlog(obs[k])).square().sum(-1) for k in self.obs_dims)


class TwoHotHead(nn.Module):
    """MLP + zero-initialised 255-bin symexp two-hot output (reward and critic)."""

    def __init__(self, feat_dim: int, units: int, layers: int, bins: int) -> None:
        super().__init__()
        self.mlp = MLP(feat_dim, units, layers)
        self.out = Linear(units, bins, outscale=0.0)
        self.register_buffer("bins", symexp_bins(bins), persistent=False)

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        return self.out(self.mlp(features)).float()

    def mean(self, features: torch.Tensor) -> torch.Tensor:
        return twohot_mean(self.logits(features), self.bins)

    def loss(self, features: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return twohot_loss(self.logits(features), target, self.bins)


class ContinueHead(nn.Module):
    """MLP + Bernoulli logit of 'the episode continues', with the discount folded into the target."""

    def __init__(self, feat_dim: int, units: int, layers: int) -> None:
        super().__init__()
        self.mlp = MLP(feat_dim, units, layers)
        self.out = Linear(units, 1)

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        return self.out(self.mlp(features)).squeeze(-1).float()

    def prob(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(features))


@dataclass
class WorldModelOutput:
    """What the behaviour learner needs from a world-model pass over a replayed batch."""

    loss: torch.Tensor
    posterior: Latent
    metrics: dict[str, torch.Tensor]


class WorldModel(nn.Module):
    """All world-model parts and the world-model loss (the paper's eq. 1-6)."""

    PARTS = (
        "encoder",
        "rssm.sequence_model",
        "rssm.dynamics_predictor",
        "rssm.posterior",
        "decoder",
        "reward_head",
        "continue_head",
    )

    def __init__(self, obs_dims: dict[str, int], action_dim: int, size: ModelSize, config: DreamerConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(obs_dims, size)
        self.rssm = RSSM(size, self.encoder.out_features, action_dim, config.unimix)
        self.feat_dim = size.stoch * size.classes + size.deter
        self.decoder = Decoder(obs_dims, self.feat_dim, size)
        self.reward_head = TwoHotHead(self.feat_dim, size.units, size.head_layers, size.bins)
        self.continue_head = ContinueHead(self.feat_dim, size.units, size.head_layers)

    def loss(
        self,
        batch: dict[str, torch.Tensor],
        start: Latent,
        prev_actions: torch.Tensor,
        scales: dict[str, float],
    ) -> WorldModelOutput:
        """World-model loss on (B, T) sequences; ``scales`` weights rec, rew, con, dyn and rep.

        A term whose scale is zero is not computed at all, so a reward-free batch may carry no
        reward entry and frozen heads see no forward pass.
        """
        cfg = self.config
        obs = {k: batch[k] for k in self.encoder.keys}
        tokens = self.encoder(obs)
        post, post_logits = self.rssm.observe(start, prev_actions, tokens, batch["is_first"])
        prior_logits = self.rssm.dynamics_predictor(post.deter)
        dyn, rep, metrics = self.rssm.kl_losses(post_logits, prior_logits, cfg.free_nats)
        feats = post.features()
        losses = {"dyn": dyn, "rep": rep}
        if scales.get("rec", 0.0):
            losses["rec"] = self.decoder.loss(feats, obs)
        if scales.get("rew", 0.0):
            losses["rew"] = self.reward_head.loss(feats, batch["reward"])
        if scales.get("con", 0.0):
            cont = (1.0 - batch["is_terminal"].float()) * (1.0 - 1.0 / cfg.horizon)
            losses["con"] = bernoulli_nll(self.continue_head.logits(feats), cont)
        total = sum(scales.get(k, 0.0) * v.mean() for k, v in losses.items())
        metrics.update({f"loss_{k}": v.detach().mean() for k, v in losses.items()})
        return WorldModelOutput(total, post, metrics)
