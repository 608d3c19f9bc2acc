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

from sb3_dreamer.cnn import ImageDecoder, ImageEncoder
from sb3_dreamer.distributions import (
    bernoulli_nll,
    categorical_entropy,
    categorical_kl,
    gumbel,
    mode_onehot,
    sample_onehot,
    symexp,
    symexp_bins,
    symlog,
    twohot_loss,
    twohot_mean,
    unimix_logits,
)
from sb3_dreamer.nn import MLP, BlockLinear, Linear, NormLinear, RMSNorm, block_matmul, rms_norm
from sb3_dreamer.observations import ObservationSpec, image_shape, stages
from sb3_dreamer.presets import DreamerConfig, ModelSize
from sb3_dreamer.scan import ObserveScan, ScanShape, ScanSteps


@dataclass
class Latent:
    """An RSSM state: deterministic ``deter`` (..., D) and one-hot stochastic ``stoch`` (..., S, C)."""

    deter: torch.Tensor
    stoch: torch.Tensor

    def features(self) -> torch.Tensor:
        """The input of every head: [flattened stoch, deter]."""
        return torch.cat([self.stoch.flatten(-2), self.deter], -1)

    def detach(self) -> Latent:
        return Latent(self.deter.detach(), self.stoch.detach())


class SequenceModel(nn.Module):
    """h_t = f(h_{t-1}, z_{t-1}, a_{t-1}): the 2025 block GRU with separate input projections.

    The parameters keep the recipe's layout (three input NormLinears, two block-diagonal layers);
    :meth:`stepper` assembles them once into a few dense matrices, so that a loop over time runs
    a handful of kernels per step: small models are launch-bound, on GPU and CPU alike.
    """

    #: Dense entries up to which a block-diagonal layer runs as one dense matmul, per device
    #: type: on CUDA up to size12m, where launches cost more than the 8x FLOPs; on CPU only for
    #: tiny widths, since there size1m's imagination is FLOP-bound.
    DENSE_LIMIT = {"cuda": 1 << 24, "cpu": 1 << 16}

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

    @staticmethod
    def squash_action(action: torch.Tensor) -> torch.Tensor:
        """Actions beyond unit magnitude are scaled back onto it (the recipe's input bound)."""
        return action / torch.clamp(action.abs(), min=1.0).detach()

    def forward(self, deter: torch.Tensor, stoch: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """One step; loops over time should build a :meth:`stepper` once instead."""
        return self.stepper()(deter, stoch.flatten(-2), action)

    def stepper(self) -> RecurrentStep:
        """The step with its weights assembled for the current parameters (and autocast dtype)."""
        return RecurrentStep(self)


class RecurrentStep:
    """:class:`SequenceModel`'s step over assembled weights; build one per pass over a sequence.

    The three input projections become one block-diagonal matmul with a grouped RMSNorm. The
    hidden layer's per-block input ``[deter_i, inputs]`` splits into the blocks' deter weights
    and their shared input weights, one dense matrix; small enough block-diagonal weights
    become dense matrices too (``SequenceModel.DENSE_LIMIT``). Above that limit the step is
    FLOP-bound, so the deter projection runs as its own matmul instead of multiplying the
    block-diagonal input matrix's zeros (a third of its entries are nonzero). Gradients reach the
    recipe's parameters through the assembly. Under autocast the weights are cast here, once.
    """

    def __init__(self, model: SequenceModel) -> None:
        device = model.hidden.weight.device.type
        self.dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else None
        projections = (model.deter_in, model.stoch_in, model.action_in)
        limit = SequenceModel.DENSE_LIMIT.get(device, 0)
        self.dense = 3 * model.deter * model.deter <= limit
        if self.dense:
            self.in_weight = self._cast(torch.block_diag(*(p[0].weight.t() for p in projections)))
            self.in_bias = self._cast(torch.cat([p[0].bias for p in projections]))
        else:
            self.deter_in_weight = self._cast(model.deter_in[0].weight.t())
            self.deter_in_bias = self._cast(model.deter_in[0].bias)
            self.in_weight = self._cast(torch.block_diag(*(p[0].weight.t() for p in projections[1:])))
            self.in_bias = self._cast(torch.cat([p[0].bias for p in projections[1:]]))
        self.in_scale = torch.stack([p[1].scale for p in projections])
        self.in_eps = model.deter_in[1].eps
        per_block = model.deter // model.blocks
        hidden = model.hidden.weight  # (blocks, per_block + 3 * hidden, per_block)
        deter_weight = hidden[:, :per_block]
        shared = hidden[:, per_block:].transpose(0, 1).reshape(-1, model.deter)
        if self.dense:
            self.hidden_weight = self._cast(torch.cat([torch.block_diag(*deter_weight.unbind(0)), shared]))
            self.gates_weight = self._cast(torch.block_diag(*model.gates.weight.unbind(0)))
        else:
            self.hidden_weight, self.shared_weight = self._cast(deter_weight), self._cast(shared)
            self.gates_weight = self._cast(model.gates.weight)
        self.hidden_bias = self._cast(model.hidden.bias)
        self.gates_bias = self._cast(model.gates.bias)
        self.hidden_norm = model.hidden_norm
        self.blocks = model.blocks

    def _cast(self, weight: torch.Tensor) -> torch.Tensor:
        return weight if self.dtype is None else weight.to(self.dtype)

    def __call__(self, deter: torch.Tensor, stoch: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Next deter from ``deter`` (..., D), flat ``stoch`` (..., S*C) and ``action`` (..., A)."""
        lead = deter.shape[:-1]
        flat = deter.reshape(-1, deter.shape[-1])
        action = SequenceModel.squash_action(action).reshape(flat.shape[0], -1)
        if self.dense:
            x = torch.addmm(self.in_bias, torch.cat([flat, stoch.reshape(flat.shape[0], -1), action], -1),
                            self.in_weight)
        else:
            x = torch.cat([torch.addmm(self.deter_in_bias, flat, self.deter_in_weight),
                           torch.addmm(self.in_bias, torch.cat([stoch.reshape(flat.shape[0], -1), action], -1),
                                       self.in_weight)], -1)
        x = nn.functional.silu(rms_norm(x.unflatten(-1, self.in_scale.shape), self.in_scale, self.in_eps).flatten(-2))
        flat_in = flat.to(x.dtype)
        if self.dense:
            x = torch.addmm(self.hidden_bias, torch.cat([flat_in, x], -1), self.hidden_weight)
        else:
            x = block_matmul(flat_in, self.hidden_weight) + torch.addmm(self.hidden_bias, x, self.shared_weight)
        x = nn.functional.silu(self.hidden_norm(x))
        if self.dense:
            gates = torch.addmm(self.gates_bias, x, self.gates_weight)
        else:
            gates = block_matmul(x, self.gates_weight) + self.gates_bias
        gates = gates.reshape(*lead, self.blocks, 3, -1)
        reset, cand, update = (gates[..., i, :].reshape(*lead, -1) for i in range(3))
        cand = torch.tanh(torch.sigmoid(reset) * cand)
        update = torch.sigmoid(update - 1.0)
        return torch.lerp(deter, cand.to(deter.dtype), update.to(deter.dtype))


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
        self.observe_loop_step = self.observe_step
        self.scan_steps = ScanSteps()

    def compile_loops(self, enabled: bool = True) -> None:
        """Run :meth:`observe`'s per-step functions through ``torch.compile`` (or back to eager),
        which fuses their few dozen small kernels into a handful: the loop over time is launch-bound."""
        self.observe_loop_step = torch.compile(self.observe_step, dynamic=False) if enabled else self.observe_step
        self.scan_steps = ScanSteps.compiled() if enabled else ScanSteps()

    def initial(self, batch: int, device: torch.device, dtype: torch.dtype = torch.float32) -> Latent:
        return Latent(
            torch.zeros(batch, self.size.deter, device=device, dtype=dtype),
            torch.zeros(batch, self.size.stoch, self.size.classes, device=device, dtype=dtype),
        )

    def log_probs(self, logits: torch.Tensor) -> torch.Tensor:
        return unimix_logits(logits, self.unimix)

    def observe_step(
        self,
        state: Latent,
        prev_action: torch.Tensor,
        tokens: torch.Tensor,
        is_first: torch.Tensor,
        sample: bool = True,
        step: RecurrentStep | None = None,
    ) -> tuple[Latent, torch.Tensor]:
        """One posterior step; ``is_first`` rows start from the zero state and zero action.

        ``step`` is a :meth:`SequenceModel.stepper` built once for a loop over time; without it
        the step is built here.
        """
        step = step if step is not None else self.sequence_model.stepper()
        keep = (~is_first).to(tokens.dtype).unsqueeze(-1)
        deter = step(state.deter * keep, state.stoch.flatten(-2) * keep, prev_action * keep)
        logits = self.posterior(torch.cat([deter, tokens], -1))
        log_probs = self.log_probs(logits)
        stoch = sample_onehot(log_probs) if sample else mode_onehot(log_probs)
        return Latent(deter, stoch.to(deter.dtype)), logits

    def observe(
        self, state: Latent, prev_actions: torch.Tensor, tokens: torch.Tensor, is_first: torch.Tensor
    ) -> tuple[Latent, torch.Tensor]:
        """Posterior states and logits over (B, T) sequences.

        In float32 the loop is one :class:`~sb3_dreamer.scan.ObserveScan` node (its backward by
        hand, weight gradients over all steps at once); under autocast it is autograd through
        :meth:`observe_step`, whose casts the scan does not reproduce.
        """
        if not torch.is_autocast_enabled(tokens.device.type):
            return self.observe_scan(state, prev_actions, tokens, is_first)
        step = self.sequence_model.stepper()
        deters, stochs, logits = [], [], []
        for t in range(tokens.shape[1]):
            # The first step runs eagerly: its state carries no gradient, so compiling it would
            # build a second graph for one call per update.
            observe_step = self.observe_step if t == 0 else self.observe_loop_step
            state, logit = observe_step(state, prev_actions[:, t], tokens[:, t], is_first[:, t], step=step)
            deters.append(state.deter)
            stochs.append(state.stoch)
            logits.append(logit)
        return Latent(torch.stack(deters, 1), torch.stack(stochs, 1)), torch.stack(logits, 1)

    def scan_parameters(self) -> tuple[nn.Parameter, ...]:
        """The parameters :class:`~sb3_dreamer.scan.ObserveScan` takes, in its order."""
        seq, post = self.sequence_model, self.posterior
        return (seq.deter_in[0].weight, seq.deter_in[0].bias, seq.deter_in[1].scale,
                seq.stoch_in[0].weight, seq.stoch_in[0].bias, seq.stoch_in[1].scale,
                seq.hidden.weight, seq.hidden.bias, seq.hidden_norm.scale, seq.gates.weight, seq.gates.bias,
                post.mlp[0][0].weight, post.mlp[0][1].scale, post.out.weight, post.out.bias)

    def observe_scan(
        self, state: Latent, prev_actions: torch.Tensor, tokens: torch.Tensor, is_first: torch.Tensor
    ) -> tuple[Latent, torch.Tensor]:
        """:meth:`observe` as one :class:`~sb3_dreamer.scan.ObserveScan`: the masked action
        projection and the token half of the posterior's first layer for all steps first, then the
        loop, with every step's Gumbel noise drawn up front."""
        seq, first = self.sequence_model, self.posterior.mlp[0][0]
        size = self.size
        keep = (~is_first).to(tokens.dtype).transpose(0, 1).unsqueeze(-1)
        action_x = seq.action_in(SequenceModel.squash_action(prev_actions).transpose(0, 1) * keep)
        token_x = nn.functional.linear(tokens.transpose(0, 1), first.weight[:, size.deter:], first.bias)
        uniform = torch.rand(*tokens.shape[:2], size.stoch, size.classes, device=tokens.device, dtype=tokens.dtype)
        noise = gumbel(uniform).transpose(0, 1)
        shape = ScanShape(size.stoch, size.classes, size.blocks, seq.deter_in[1].eps, seq.hidden_norm.eps,
                          self.posterior.mlp[0][1].eps, self.unimix)
        deter, stoch, logits = ObserveScan.apply(shape, self.scan_steps, state.deter, state.stoch.flatten(-2), keep,
                                                 action_x, token_x, noise, *self.scan_parameters())
        latent_shape = (size.stoch, size.classes)
        return (Latent(deter.transpose(0, 1), stoch.transpose(0, 1).unflatten(-1, latent_shape)),
                logits.transpose(0, 1).unflatten(-1, latent_shape))

    def imagine_step(self, state: Latent, action: torch.Tensor, step: RecurrentStep | None = None,
                     uniform: torch.Tensor | None = None) -> Latent:
        """One prior step: advance the sequence model and sample z from the dynamics predictor.

        ``step`` as in :meth:`observe_step`; ``uniform`` the sample's noise (``sample_onehot``).
        """
        step = step if step is not None else self.sequence_model.stepper()
        deter = step(state.deter, state.stoch.flatten(-2), action)
        stoch = sample_onehot(self.log_probs(self.dynamics_predictor(deter)), uniform)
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
    """Observations -> tokens: symlog-squashed vectors through an MLP, images (their channels
    stacked, scaled to [-0.5, 0.5], no symlog) through the CNN; the two token parts concatenated."""

    def __init__(self, specs: dict[str, ObservationSpec], size: ModelSize) -> None:
        super().__init__()
        self.keys = list(specs)
        self.specs = dict(specs)
        self.vector_keys = [k for k, spec in specs.items() if not spec.image]
        self.image_keys = [k for k, spec in specs.items() if spec.image]
        self.out_features = 0
        if self.vector_keys:
            self.mlp = MLP(sum(specs[k].shape[0] for k in self.vector_keys), size.units, size.encoder_layers)
            self.out_features += self.mlp.out_features
        if self.image_keys:
            channels, *resolution = image_shape(specs)
            self.cnn = ImageEncoder(channels, tuple(resolution), stages(*resolution), size)
            self.out_features += self.cnn.out_features

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Tokens (..., out_features) of observations with any leading batch dimensions."""
        tokens = []
        if self.vector_keys:
            tokens.append(self.mlp(symlog(torch.cat([obs[k] for k in self.vector_keys], -1))))
        if self.image_keys:
            images = torch.cat([obs[k].float() * self.specs[k].pixel_scale for k in self.image_keys], -3)
            lead = images.shape[:-3]
            tokens.append(self.cnn(images.flatten(0, -4) - 0.5).unflatten(0, lead))
        return torch.cat(tokens, -1)


class Decoder(nn.Module):
    """Latent features -> per-key predictions: symlog(vector) from an MLP, images in [0, 1] from
    the CNN decoder; both trained with the squared error summed over each key's elements."""

    def __init__(self, specs: dict[str, ObservationSpec], size: ModelSize) -> None:
        super().__init__()
        self.specs = dict(specs)
        self.vector_dims = {k: spec.shape[0] for k, spec in specs.items() if not spec.image}
        self.image_channels = {k: spec.shape[0] for k, spec in specs.items() if spec.image}
        self.stoch_dim = size.stoch * size.classes
        if self.vector_dims:
            self.mlp = MLP(self.stoch_dim + size.deter, size.units, size.decoder_layers)
            self.out = Linear(size.units, sum(self.vector_dims.values()))
        if self.image_channels:
            _, *resolution = image_shape(specs)
            self.cnn = ImageDecoder(sum(self.image_channels.values()), tuple(resolution), stages(*resolution), size)

    def forward(self, features: torch.Tensor) -> dict[str, torch.Tensor]:
        preds = {}
        if self.vector_dims:
            vectors = self.out(self.mlp(features)).split(list(self.vector_dims.values()), -1)
            preds.update(zip(self.vector_dims, vectors))
        if self.image_channels:
            lead = features.shape[:-1]
            flat = features.reshape(-1, features.shape[-1])
            images = self.cnn(flat[:, self.stoch_dim:], flat[:, : self.stoch_dim]).unflatten(0, lead)
            preds.update(zip(self.image_channels, images.split(list(self.image_channels.values()), -3)))
        return preds

    def loss(self, features: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Squared error summed over keys and elements: vectors in symlog space, pixels in [0, 1]."""
        preds = self(features)
        errors = [(preds[k].float() - symlog(obs[k])).square().sum(-1) for k in self.vector_dims]
        errors += [(preds[k].float() - obs[k].float() * self.specs[k].pixel_scale).square().sum((-3, -2, -1))
                   for k in self.image_channels]
        return sum(errors)

    def in_observation_units(self, preds: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Predictions as observations: vectors through symexp, images back to their stored range."""
        return {k: symexp(v.float()) if k in self.vector_dims else v.float() / self.specs[k].pixel_scale
                for k, v in preds.items()}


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

    def __init__(self, specs: dict[str, ObservationSpec], action_dim: int, size: ModelSize,
                 config: DreamerConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(specs, size)
        self.rssm = RSSM(size, self.encoder.out_features, action_dim, config.unimix)
        self.feat_dim = size.stoch * size.classes + size.deter
        self.decoder = Decoder(specs, size)
        self.reward_head = TwoHotHead(self.feat_dim, size.units, size.head_layers, size.bins)
        self.continue_head = ContinueHead(self.feat_dim, size.units, size.head_layers)
        self.posterior_loss_run = self.posterior_loss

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
        obs = {k: batch[k] for k in self.encoder.keys}
        tokens = self.encoder(obs)
        post, post_logits = self.rssm.observe(start, prev_actions, tokens, batch["is_first"])
        targets = {k: batch[k] for k in ("reward", "is_terminal") if k in batch}
        total, metrics = self.posterior_loss_run(post, post_logits, obs, targets, scales)
        return WorldModelOutput(total, post, metrics)

    def compile_loops(self, enabled: bool = True) -> None:
        """The RSSM's loops (:meth:`RSSM.compile_loops`) and :meth:`posterior_loss` through
        ``torch.compile``, or back to eager: the loss's heads over every posterior state are chains
        of small ops (KL over 32 categoricals, 255-bin two-hot) that inductor fuses, backward included."""
        self.rssm.compile_loops(enabled)
        self.posterior_loss_run = torch.compile(self.posterior_loss, dynamic=False) if enabled else self.posterior_loss

    def posterior_loss(self, post: Latent, post_logits: torch.Tensor, obs: dict[str, torch.Tensor],
                       targets: dict[str, torch.Tensor], scales: dict[str, float]):
        """The loss terms read from the posterior states: KL to the prior, reconstruction, reward
        and continue; the weighted total and metrics."""
        cfg = self.config
        prior_logits = self.rssm.dynamics_predictor(post.deter)
        dyn, rep, metrics = self.rssm.kl_losses(post_logits, prior_logits, cfg.free_nats)
        feats = post.features()
        losses = {"dyn": dyn, "rep": rep}
        if scales.get("rec", 0.0):
            losses["rec"] = self.decoder.loss(feats, obs)
        if scales.get("rew", 0.0):
            losses["rew"] = self.reward_head.loss(feats, targets["reward"])
        if scales.get("con", 0.0):
            cont = (1.0 - targets["is_terminal"].float()) * (1.0 - 1.0 / cfg.horizon)
            losses["con"] = bernoulli_nll(self.continue_head.logits(feats), cont)
        total = sum(scales.get(k, 0.0) * v.mean() for k, v in losses.items())
        metrics.update({f"loss_{k}": v.detach().mean() for k, v in losses.items()})
        return total, metrics
