"""Stage 2 of Algorithm 1 by default: Q, target Q, V, policy (Eq. 1-3) and the affordance model (Eq. 4-5).

The encoder's frozen part (SCALE: the VQ-VAE trunk after stage 1) is computed once per dataset
frame (:func:`cache_codes`) and every update reads latents from the cache through the fine-tuned
part (SCALE: code embeddings and head). Only Q's loss sends gradient into it (Algorithm 1, line 6):
the value component detaches the latents for V and the policy, the affordance model its own.

What the components provide for this loop is declared in :mod:`scaleframe.interfaces`: the
encoder is a :class:`~scaleframe.interfaces.CodeCachingEncoder`, the value an
:class:`~scaleframe.interfaces.IQLValue`, the affordance a
:class:`~scaleframe.interfaces.TrainableAffordance`. The batches (:class:`IQLBatches`,
:func:`relabel_config`) and :func:`cache_codes` serve the components' own stage-2 loops as well.
"""

from __future__ import annotations

import numpy as np
import torch

from scaleframe.data import RelabelConfig, RelabelledSampler
from scaleframe.interfaces import (
    AffordanceModel,
    CodeCachingEncoder,
    GoalHorizon,
    IQLValue,
    TrainableAffordance,
)
from scaleframe.training.loop import stage_loop
from scaleframe.training.run import TrainingRun

DEFAULT = "the default stage 2"


@torch.no_grad()
def cache_codes(encoder: CodeCachingEncoder, rgb: np.ndarray, batch_size: int = 256) -> torch.Tensor:
    """The encoder's frozen part for every frame, in eval mode: ``uint8 [N, H, W, 3]`` -> ``[N, ...]``
    (the VQ-VAE's code grid, int64 ``[N, h * w]``)."""
    encoder.eval()
    return torch.cat([encoder.codes(torch.from_numpy(rgb[i:i + batch_size]))
                      for i in range(0, len(rgb), batch_size)])


def relabel_config(run: TrainingRun, by: str = DEFAULT) -> RelabelConfig:
    """Goals up to the value's ``d_max`` ahead, histories of the affordance model's ``history_len``."""
    value = run.require("value", GoalHorizon, by, module=False)
    affordance = run.require("affordance", AffordanceModel, by, module=False)
    return RelabelConfig(d_max=int(value.d_max), history=int(affordance.history_len),
                         negative_fraction=run.train.negative_fraction)


def n_step_targets(batch: dict[str, torch.Tensor], collisions: np.ndarray, n: int, gamma: float,
                   cfg: RelabelConfig) -> dict[str, torch.Tensor]:
    """The positives' Q targets over up to ``n`` real steps: (reward sum, discount, t_next, terminal).

    Why: a one-step backup moves the goal's value back one frame per sweep of the target network,
    so reaching d_max frames takes d_max sweeps; n real rewards move it n frames per sweep.
    A positive with offset k takes m = min(n, k) steps and ends terminal at its goal when m = k
    (the goal reward is 0), or at the first collision on the way (collision reward); otherwise
    its target bootstraps from V(s_{t+m}, g) with discount gamma^m. k = 0 keeps its one-step
    target (reached, terminal); negatives keep theirs (Q's positive term ignores them).
    """
    t, k, negative = batch["t"].numpy(), batch["offset"].numpy(), batch["negative"].numpy()
    positive = ~negative & (k > 0)
    m = np.where(positive, np.clip(k, 1, n), 1)
    j = np.arange(n)
    window = np.minimum(t[:, None] + j[None, :], len(collisions) - 1)
    hit = collisions[window] & (j[None, :] < m[:, None])
    crashed = hit.any(1)
    steps = np.where(crashed, hit.argmax(1) + 1, m)  # rewards collected before the episode ends
    geometric = steps.astype(np.float64) if gamma == 1.0 else (1.0 - gamma ** steps) / (1.0 - gamma)
    reward_sum = cfg.step_reward * geometric + crashed * gamma ** (steps - 1) * (
        cfg.collision_reward - cfg.step_reward)
    terminal = crashed | (steps == k)
    out = {"reward": batch["reward"].clone(), "terminal": batch["terminal"].clone(),
           "t_next": batch["t_next"].clone(), "discount": torch.full_like(batch["reward"], gamma)}
    sel = torch.from_numpy(positive)
    out["reward"][sel] = torch.from_numpy(reward_sum.astype(np.float32))[sel]
    out["terminal"][sel] = torch.from_numpy(terminal.astype(np.float32))[sel]
    out["t_next"][sel] = torch.from_numpy((t + steps).astype(np.int64))[sel]
    out["discount"][sel] = torch.from_numpy((gamma ** steps).astype(np.float32))[sel]
    return out


class IQLBatches:
    """Relabelled batches with their Q targets, as every IQL loop draws them (this stage and the
    conv encoder's pixel loop): one-step (Eq. 1 as printed) or n-step (``value.n_step``)."""

    def __init__(self, run: TrainingRun, by: str = DEFAULT) -> None:
        self.sampler = RelabelledSampler(run.train_data, relabel_config(run, by), seed=run.config.core.seed * 1009 + 2)
        value = run.require("value", IQLValue, by)
        self.n_step, self.gamma = int(value.n_step), float(value.gamma)
        self.collisions = run.train_data.collisions
        self.batch_size = run.train.batch_size

    def sample(self) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """(batch, targets: reward, terminal, t_next, extra keyword arguments of ``value.loss``)."""
        b = self.sampler.sample(self.batch_size)
        if self.n_step > 1:
            target = n_step_targets(b, self.collisions, self.n_step, self.gamma, self.sampler.config)
            return b, target, {"discount": target["discount"]}
        return b, {"reward": b["reward"], "terminal": b["terminal"], "t_next": b["t_next"]}, {}


def train_stage2(run: TrainingRun) -> dict[str, float]:
    encoder = run.require("encoder", CodeCachingEncoder, DEFAULT)
    value = run.require("value", IQLValue, DEFAULT)
    affordance = run.require("affordance", TrainableAffordance, DEFAULT)
    gen = run.generator(2)
    codes = cache_codes(encoder, run.train_data.rgb)
    batches = IQLBatches(run)

    def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
        b, target, extra = batches.sample()
        n, h = b["history"].shape
        # phi fine-tuned through Q only: z_t and z_g keep their graph, the rest is detached;
        # one head call per group rather than one per tensor
        z_t, z_g = encoder.latent_from_codes(codes[torch.cat([b["t"], b["goal"]])]).split(n)
        with torch.no_grad():
            rest = encoder.latent_from_codes(codes[torch.cat([target["t_next"], b["history"].flatten()])])
            z_next, history = rest[:n], rest[n:].view(n, h, -1)
        loss_iql, m_iql = value.loss(z_t, z_g, z_next, b["action"], target["reward"], target["terminal"],
                                     b["negative"], **extra)
        loss_aff, m_aff = affordance.loss(history, z_g, ~b["negative"], gen)
        return loss_iql + loss_aff, {**m_iql, **m_aff}

    params = [*encoder.finetune_parameters(), *value.trainable_parameters(), *affordance.parameters()]
    modules = {"encoder": encoder, "value": value, "affordance": affordance}
    return stage_loop(run, 2, run.train.stage2_steps, modules, params, loss, gen,
                      after_step=lambda step: value.soft_update_targets(),  # Algorithm 1, line 7
                      sampler=batches.sampler)
