"""Behaviour learning in imagination: actor, critic, lambda-returns and return normalisation."""

from __future__ import annotations

import math

import torch
from gymnasium import spaces
from torch import nn

from sb3_dreamer.distributions import (
    bounded_normal_params,
    categorical_entropy,
    categorical_kl,
    normal_entropy,
    normal_kl,
    normal_log_prob,
    sample_onehot,
    twohot_loss,
    twohot_mean,
)
from sb3_dreamer.nn import MLP, Linear
from sb3_dreamer.presets import DreamerConfig, ModelSize
from sb3_dreamer.world_model import RSSM, ContinueHead, Latent, RecurrentStep, TwoHotHead


class Actor(nn.Module):
    """pi(a | h, z): a bounded normal for Box actions, a plain categorical for Discrete ones.

    Continuous actions live in [-1, 1] (the agent rescales them to the Box); discrete ones are
    one-hot vectors. As in the official policy head, no unimix is mixed into the categorical:
    unimix belongs to the RSSM's latents.
    """

    def __init__(self, feat_dim: int, action_space: spaces.Space, size: ModelSize, config: DreamerConfig) -> None:
        super().__init__()
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.action_dim = int(action_space.n) if self.discrete else int(math.prod(action_space.shape))
        self.config = config
        self.mlp = MLP(feat_dim, size.units, size.actor_layers)
        out_dim = self.action_dim if self.discrete else 2 * self.action_dim
        self.out = Linear(size.units, out_dim, outscale=config.actor_outscale)

    def _params(self, features: torch.Tensor):
        x = self.out(self.mlp(features)).float()
        if self.discrete:
            return torch.log_softmax(x, -1), None
        mean_raw, std_raw = x.chunk(2, -1)
        return bounded_normal_params(mean_raw, std_raw, self.config.actor_min_std, self.config.actor_max_std)

    def sample(self, features: torch.Tensor, deterministic: bool = False,
               noise: torch.Tensor | None = None) -> torch.Tensor:
        """An action per state; ``noise`` is drawn here when None: N(0, 1) of the action's shape
        for Box actions, uniform of the logits' shape for Discrete ones."""
        a, b = self._params(features)
        if self.discrete:
            if deterministic:
                return nn.functional.one_hot(a.argmax(-1), self.action_dim).float()
            return sample_onehot(a, noise).detach()
        if deterministic:
            return a
        return a + b * (torch.randn_like(a) if noise is None else noise)

    def noise(self, *lead: int, device: torch.device) -> torch.Tensor:
        """The noise of :meth:`sample` for ``lead`` states at once."""
        if self.discrete:
            return torch.rand(*lead, self.action_dim, device=device)
        return torch.randn(*lead, self.action_dim, device=device)

    def kl_to(self, anchor: Actor, features: torch.Tensor) -> torch.Tensor:
        """KL(pi(. | s) || anchor(. | s)) per state: how far this actor's action distribution has
        moved from ``anchor``'s (no gradient reaches ``anchor``)."""
        a, b = self._params(features)
        with torch.no_grad():
            a0, b0 = anchor._params(features)
        return categorical_kl(a, a0) if self.discrete else normal_kl(a, b, a0, b0)

    def log_prob_entropy(self, features: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        a, b = self._params(features)
        if self.discrete:
            return (actions * a).sum(-1), categorical_entropy(a)
        return normal_log_prob(actions, a, b), normal_entropy(b)


def percentiles(x: torch.Tensor, levels: tuple[float, ...]) -> list[torch.Tensor]:
    """Linearly interpolated quantiles of a 1-D tensor, as ``torch.quantile`` computes them.

    The positions are Python numbers known from the static length, so unlike
    ``torch.quantile`` nothing is validated on the device and no host sync happens.
    """
    ordered = torch.sort(x).values
    out = []
    for level in levels:
        pos = level * (len(ordered) - 1)
        lo = math.floor(pos)
        hi = min(lo + 1, len(ordered) - 1)
        out.append(torch.lerp(ordered[lo], ordered[hi], pos - lo))
    return out


class ReturnNormalizer(nn.Module):
    """EMA of the 5th and 95th return percentiles; scale = max(limit, p95 - p5).

    The statistics are buffers, so they are saved with the policy and all-reduced like any
    tensor.
    """

    def __init__(self, rate: float, limit: float, low: float, high: float) -> None:
        super().__init__()
        self.rate, self.limit = rate, limit
        self.quantile_levels = (low / 100.0, high / 100.0)
        self.register_buffer("low", torch.zeros(()))
        self.register_buffer("high", torch.zeros(()))

    @torch.no_grad()
    def update(self, returns: torch.Tensor) -> None:
        low, high = percentiles(returns.detach().float().flatten(), self.quantile_levels)
        self.low.lerp_(low, self.rate)
        self.high.lerp_(high, self.rate)

    def scale(self) -> torch.Tensor:
        return torch.clamp(self.high - self.low, min=self.limit)


def lambda_return(
    reward: torch.Tensor,
    cont: torch.Tensor,
    bootstrap: torch.Tensor,
    lam: float | torch.Tensor,
    discount: float,
) -> torch.Tensor:
    """TD(lambda) returns R_t = r_{t+1} + g c_{t+1} ((1 - l_{t+1}) V_{t+1} + l_{t+1} R_{t+1}).

    All inputs are (N, T+1); ``lam`` may be a (N, T+1) tensor so that a truncated replay step
    bootstraps fully. Returns (N, T) for t = 0 .. T-1, with R_T = V_T.
    """
    # A float lam stays a Python number: making it a device tensor would copy from the host,
    # which CUDA-graph capture forbids.
    lam_next = lam[:, 1:] if isinstance(lam, torch.Tensor) else torch.full_like(reward[:, 1:], lam)
    live = cont[:, 1:] * discount
    interm = reward[:, 1:] + (1.0 - lam_next) * live * bootstrap[:, 1:]
    ret = bootstrap[:, -1]
    rets = []
    for t in reversed(range(live.shape[1])):
        ret = interm[:, t] + live[:, t] * lam_next[:, t] * ret
        rets.append(ret)
    return torch.stack(rets[::-1], 1)


class Behavior(nn.Module):
    """Actor, critic, slow critic and return normaliser, with the imagination and replay losses."""

    def __init__(self, feat_dim: int, action_space: spaces.Space, size: ModelSize, config: DreamerConfig) -> None:
        super().__init__()
        self.config = config
        self.actor = Actor(feat_dim, action_space, size, config)
        self.critic = TwoHotHead(feat_dim, size.units, size.critic_layers, size.bins)
        self.slow_critic = TwoHotHead(feat_dim, size.units, size.critic_layers, size.bins)
        self.slow_critic.load_state_dict(self.critic.state_dict())
        self.slow_critic.requires_grad_(False)
        self.retnorm = ReturnNormalizer(config.retnorm_rate, config.retnorm_limit, config.retnorm_low,
                                        config.retnorm_high)
        self.imagine_loop_step = self.imagine_step
        self.imagination_loss_run = self.imagination_loss
        self.replay_loss_run = self.replay_loss

    def compile_loops(self, enabled: bool = True) -> None:
        """Run :meth:`imagine`'s per-step function through ``torch.compile`` (see RSSM.compile_loops),
        and :meth:`imagination_loss` and :meth:`replay_loss` too (``*_run``): their heads over every
        state are memory-bound chains of small ops (255-bin softmaxes, two-hot targets) that
        inductor fuses, backward included."""
        self.imagine_loop_step = torch.compile(self.imagine_step, dynamic=False) if enabled else self.imagine_step
        self.imagination_loss_run = (torch.compile(self.imagination_loss, dynamic=False) if enabled
                                     else self.imagination_loss)
        self.replay_loss_run = torch.compile(self.replay_loss, dynamic=False) if enabled else self.replay_loss

    def imagine_step(self, rssm: RSSM, state: Latent, step: RecurrentStep, action_noise: torch.Tensor,
                     latent_noise: torch.Tensor) -> tuple[torch.Tensor, Latent]:
        """The actor's action in ``state`` and the prior state it leads to, from the given noise."""
        action = self.actor.sample(state.features(), noise=action_noise)
        return action, rssm.imagine_step(state, action, step, latent_noise)

    @torch.no_grad()
    def imagine(self, rssm: RSSM, start: Latent, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Roll the prior forward ``horizon`` steps under the actor from ``start`` states.

        No gradient flows through imagination (the recipe's ``ac_grads=False``), so the rollout
        runs without autograd; the noise of every step is drawn before the loop, in two calls.
        Returns features (N, H+1, F) and the action taken at each (N, H+1, A).
        """
        state = start.detach()
        step = rssm.sequence_model.stepper()
        n, device = state.deter.shape[0], state.deter.device
        action_noise = self.actor.noise(n, horizon + 1, device=device)
        latent_noise = torch.rand(n, horizon, *state.stoch.shape[1:], device=device)
        feats, actions = [state.features()], []
        for t in range(horizon):
            action, state = self.imagine_loop_step(rssm, state, step, action_noise[:, t], latent_noise[:, t])
            actions.append(action)
            feats.append(state.features())
        actions.append(self.actor.sample(feats[-1], noise=action_noise[:, horizon]))
        return torch.stack(feats, 1), torch.stack(actions, 1)

    def imagination_loss(
        self, feats: torch.Tensor, actions: torch.Tensor, reward_head: TwoHotHead, continue_head: ContinueHead
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """REINFORCE actor loss and critic loss on imagined trajectories.

        Returns per-rollout actor and critic losses (N,), the lambda-return at each start state
        (N,) for the replay critic loss, and metrics.
        """
        cfg = self.config
        with torch.no_grad():
            reward = reward_head.mean(feats)
            cont = continue_head.prob(feats)
            slow_value = self.slow_critic.mean(feats[:, :-1])
        critic_logits = self.critic.logits(feats)
        value = twohot_mean(critic_logits.detach(), self.critic.bins)
        weight = torch.cumprod(cont, 1)
        ret = lambda_return(reward, cont, value, cfg.lam, 1.0)
        self.retnorm.update(ret)
        adv = (ret - value[:, :-1]) / self.retnorm.scale()
        logp, entropy = self.actor.log_prob_entropy(feats[:, :-1], actions[:, :-1])
        actor_loss = weight[:, :-1] * -(logp * adv + cfg.actent * entropy)
        critic_loss = weight[:, :-1] * self._critic_loss(critic_logits[:, :-1], ret, slow_value)
        metrics = {
            "imag_return": ret.mean(),
            "imag_reward": reward.mean(),
            "imag_cont": cont.mean(),
            "actor_entropy": entropy.mean().detach(),
            "return_scale": self.retnorm.scale(),
            "advantage_mag": adv.abs().mean(),
        }
        return actor_loss.mean(1), critic_loss.mean(1), ret[:, 0], metrics

    def replay_loss(
        self,
        feats: torch.Tensor,
        reward: torch.Tensor,
        is_last: torch.Tensor,
        is_terminal: torch.Tensor,
        bootstrap: torch.Tensor,
    ) -> torch.Tensor:
        """Critic loss on replayed posterior states, bootstrapped by the imagined returns.

        ``feats`` keep their gradient so that this loss also shapes the representation.
        Returns the per-step loss (B, K-1).
        """
        cfg = self.config
        cont = 1.0 - is_terminal.float()
        lam = cfg.lam * (1.0 - is_last.float())
        ret = lambda_return(reward, cont, bootstrap, lam, 1.0 - 1.0 / cfg.horizon)
        with torch.no_grad():
            slow_value = self.slow_critic.mean(feats[:, :-1])
        weight = 1.0 - is_last[:, :-1].float()
        return weight * self._critic_loss(self.critic.logits(feats[:, :-1]), ret.detach(), slow_value)

    def cloning_loss(self, feats: torch.Tensor, actions: torch.Tensor, demonstrated: torch.Tensor) -> torch.Tensor:
        """The actor's mean negative log-likelihood of the ``demonstrated`` steps' actions, taken
        in the replayed posterior states ``feats`` (B, T, F); zero when the batch holds none.

        The states are detached: cloning shapes the actor only, never the representation.
        """
        logp, _ = self.actor.log_prob_entropy(feats, actions)
        mask = demonstrated.float()
        return -(logp * mask).sum() / mask.sum().clamp(min=1.0)

    def _critic_loss(self, logits: torch.Tensor, target: torch.Tensor, slow_value: torch.Tensor) -> torch.Tensor:
        """Two-hot NLL of the return target plus the slow-critic regulariser, from one set of logits."""
        bins = self.critic.bins
        return twohot_loss(logits, target.detach(), bins) + self.config.slowreg * twohot_loss(logits, slow_value, bins)

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        torch._foreach_lerp_(list(self.slow_critic.parameters()), list(self.critic.parameters()),
                             self.config.slow_critic_rate)
