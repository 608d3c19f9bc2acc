"""One DreamerV3 update: world model, imagination, actor and critic, as a single static step.

:class:`DreamerUpdate` computes every loss of the recipe on a replayed batch of shape
(B, T + 1) (one step of replay context, then T trained steps), back-propagates, steps LaProp and
the slow critic. The step has static shapes and no host syncs, so on CUDA it is captured once in
a CUDA graph and replayed afterwards, its forward runs in bf16 autocast, and the per-step functions
of its two loops over time (posterior and imagination), the world model's losses on the posterior
states, the imagination losses and the replay critic loss go through ``torch.compile``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch

from sb3_dreamer.behavior import Actor
from sb3_dreamer.policies import DreamerPolicy
from sb3_dreamer.world_model import Latent

#: Steps run eagerly on a side stream before capture, so that lazy state (optimiser moments,
#: cuBLAS workspaces) exists before the graph records.
_GRAPH_WARMUP = 3


@dataclass(frozen=True)
class LossScales:
    """Weights of the loss terms; a zero weight skips the term entirely."""

    rec: float = 1.0
    rew: float = 1.0
    con: float = 1.0
    dyn: float = 1.0
    rep: float = 0.1
    policy: float = 1.0
    value: float = 1.0
    repval: float = 0.3
    bc: float = 0.0
    anchor: float = 0.0

    @classmethod
    def from_config(cls, policy: DreamerPolicy) -> LossScales:
        c = policy.config
        return cls(c.scale_rec, c.scale_rew, c.scale_con, c.scale_dyn, c.scale_rep, c.scale_policy,
                   c.scale_value, c.scale_repval, c.scale_bc)

    def world_model(self) -> dict[str, float]:
        return {"rec": self.rec, "rew": self.rew, "con": self.con, "dyn": self.dyn, "rep": self.rep}


def dreamer_loss(policy: DreamerPolicy, batch: dict[str, torch.Tensor], scales: LossScales,
                 anchor: Actor | None = None):
    """Total loss, the posterior latents of the trained steps, and metrics; with ``scales.anchor``,
    the actor also pays that weight times its KL from ``anchor`` on the imagined states."""
    cfg = policy.config
    wm, behavior = policy.world_model, policy.behavior
    size = policy.model_size
    B = batch["action"].shape[0]
    start = Latent(batch["deter"][:, 0], batch["stoch"][:, 0].reshape(B, size.stoch, size.classes))
    seq = {k: v[:, 1:] for k, v in batch.items() if k not in ("deter", "stoch", "action", "demonstrated")}
    out = wm.loss(seq, start, batch["action"][:, :-1], scales.world_model())
    post = out.posterior
    T = post.deter.shape[1]
    K = min(cfg.imag_last or T, T)
    starts = Latent(post.deter[:, -K:].reshape(B * K, -1), post.stoch[:, -K:].reshape(B * K, size.stoch, size.classes))
    feats, actions = behavior.imagine(wm.rssm, starts, cfg.imag_length)
    actor_loss, critic_loss, start_returns, metrics = behavior.imagination_loss_run(
        feats, actions, wm.reward_head, wm.continue_head
    )
    total = out.loss + scales.policy * actor_loss.mean() + scales.value * critic_loss.mean()
    metrics.update(out.metrics)
    metrics.update(loss_policy=actor_loss.detach().mean(), loss_value=critic_loss.detach().mean())
    if scales.anchor:
        kl = behavior.actor.kl_to(anchor, feats[:, :-1]).mean()
        total = total + scales.anchor * kl
        metrics["loss_anchor"] = kl.detach()
    replay_critic = scales.repval and "reward" in seq
    post_feats = post.features() if replay_critic or scales.bc else None  # reward-free adaptation needs neither
    if replay_critic:
        repval = behavior.replay_loss_run(
            post_feats[:, -K:],
            seq["reward"][:, -K:],
            seq["is_last"][:, -K:],
            seq["is_terminal"][:, -K:],
            start_returns.detach().reshape(B, K),
        )
        total = total + scales.repval * repval.mean()
        metrics["loss_repval"] = repval.detach().mean()
    if scales.bc:
        bc = behavior.cloning_loss(post_feats.detach(), batch["action"][:, 1:], batch["demonstrated"][:, 1:])
        total = total + scales.bc * bc
        metrics["loss_bc"] = bc.detach()
    metrics["loss"] = total.detach()
    return total, post.detach(), metrics


class DreamerUpdate:
    """Runs :func:`dreamer_loss`, backward, LaProp and the slow critic; captures it on CUDA."""

    def __init__(
        self,
        policy: DreamerPolicy,
        optimizer: torch.optim.Optimizer,
        scales: LossScales,
        cuda_graph: bool | None = None,
        amp: bool | None = None,
        compile: bool | None = None,
        anchor: Actor | None = None,
    ) -> None:
        on_cuda = policy.device.type == "cuda"
        if scales.anchor and anchor is None:
            raise ValueError("scales.anchor needs the anchor actor to measure the KL from")
        self.anchor = anchor
        self.policy = policy
        self.optimizer = optimizer
        self.scales = scales
        self.cuda_graph = on_cuda if cuda_graph is None else cuda_graph
        self.amp = on_cuda if amp is None else amp
        self.compile = on_cuda if compile is None else compile
        if self.cuda_graph and not on_cuda:
            raise ValueError("cuda_graph=True needs the policy on a CUDA device")
        self._compile_loops(self.compile)
        self._calls = 0
        self._graph: torch.cuda.CUDAGraph | None = None
        self._static_batch: dict[str, torch.Tensor] | None = None
        self._static_out: tuple[Latent, dict[str, torch.Tensor]] | None = None

    def _step(self, batch: dict[str, torch.Tensor]) -> tuple[Latent, dict[str, torch.Tensor]]:
        self.optimizer.zero_grad(set_to_none=True)
        # Autocast's weight-cast cache would hold tensors from outside the graph's memory pool.
        with torch.autocast(self.policy.device.type, dtype=torch.bfloat16, enabled=self.amp,
                            cache_enabled=not self.cuda_graph):
            loss, post, metrics = dreamer_loss(self.policy, batch, self.scales, self.anchor)
        loss.backward()
        self._reduce_gradients()
        self.optimizer.step()
        self.policy.behavior.update_slow_critic()
        return post, self._reduce_metrics(metrics)

    def _compile_loops(self, enabled: bool) -> None:
        self.policy.world_model.compile_loops(enabled)
        self.policy.behavior.compile_loops(enabled)

    def _first_step(self, batch: dict[str, torch.Tensor]) -> tuple[Latent, dict[str, torch.Tensor]]:
        """The first step, which compiles the loops; a failed compile falls back to eager loops."""
        try:
            return self._step(batch)
        except Exception as error:  # torch.compile raises its backends' errors, of many types
            if not self.compile:
                raise
            warnings.warn(f"torch.compile of the DreamerV3 loops failed, so they run eagerly "
                          f"(pass compile=False to skip the attempt): {error}", stacklevel=3)
            self.compile = False
            self._compile_loops(False)
            return self._step(batch)

    def _reduce_gradients(self) -> None:
        """Hook between backward and the optimiser step; data-parallel training averages here."""

    def _reduce_metrics(self, metrics: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Hook on the step's metrics; data-parallel training averages them over ranks."""
        return metrics

    @staticmethod
    def _on_side_stream(step, batch: dict[str, torch.Tensor]) -> tuple[Latent, dict[str, torch.Tensor]]:
        """An eager step on a side stream, as CUDA-graph capture wants for its warm-up."""
        stream = torch.cuda.Stream()
        stream.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(stream):
            out = step(batch)
        torch.cuda.current_stream().wait_stream(stream)
        return out

    def __call__(self, batch: dict[str, torch.Tensor]) -> tuple[Latent, dict[str, torch.Tensor]]:
        """One update on ``batch``; returns the posterior latents (for replay) and metrics."""
        self.policy.set_training_mode(True)
        self._calls += 1
        if self._calls == 1:
            return self._first_step(batch) if not self.cuda_graph else self._on_side_stream(self._first_step, batch)
        if not self.cuda_graph:
            return self._step(batch)
        if self._graph is not None:
            for key, value in batch.items():
                self._static_batch[key].copy_(value)
            self._graph.replay()
            return self._static_out
        if self._calls <= _GRAPH_WARMUP:
            return self._on_side_stream(self._step, batch)
        self._static_batch = {k: v.clone() for k, v in batch.items()}
        graph = torch.cuda.CUDAGraph()
        self.optimizer.zero_grad(set_to_none=True)
        try:
            with torch.cuda.graph(graph):
                self._static_out = self._step(self._static_batch)
        except RuntimeError as error:
            warnings.warn(f"CUDA-graph capture of the DreamerV3 update failed, so it runs eagerly from now on "
                          f"(pass cuda_graph=False to skip the attempt): {error}", stacklevel=2)
            self.cuda_graph = False
            return self._step(batch)
        self._graph = graph
        self._graph.replay()
        return self._static_out
