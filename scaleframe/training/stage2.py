"""Stage 2 of Algorithm 1: Q, target Q, V, policy (Eq. 1-3) and the affordance model (Eq. 4-5) together.

The encoder's conv trunk is frozen after stage 1, so each dataset frame's code grid is computed
once (:func:`cache_codes`) and every update reads latents from the cache through the fine-tuned
code embeddings and head. Only Q's loss sends gradient into them (Algorithm 1, line 6): the value
component detaches the latents for V and the policy, the affordance model detaches its own.

What the components provide for this loop: the encoder ``codes``, ``latent_from_codes`` and
``finetune_parameters``; the value ``loss(z_t, z_g, z_next, action, reward, terminal, negative)``,
``trainable_parameters`` and ``soft_update_targets``; the affordance ``loss(history, z_target,
mask, generator)``.
"""

from __future__ import annotations

import numpy as np
import torch

from scaleframe.data import RelabelConfig, RelabelledSampler
from scaleframe.training.run import LoopState, TrainingRun, run_updates


@torch.no_grad()
def cache_codes(encoder: torch.nn.Module, rgb: np.ndarray, batch_size: int = 256) -> torch.Tensor:
    """The frozen trunk's code grid for every frame: ``uint8 [N, H, W, 3]`` -> int64 ``[N, h * w]``."""
    encoder.eval()
    return torch.cat([encoder.codes(torch.from_numpy(rgb[i:i + batch_size]))
                      for i in range(0, len(rgb), batch_size)])


def relabel_config(run: TrainingRun) -> RelabelConfig:
    value_cfg, aff_cfg = run.config["value"].config, run.config["affordance"].config
    return RelabelConfig(d_max=getattr(value_cfg, "d_max", 29), history=getattr(aff_cfg, "history", 4),
                         negative_fraction=run.train.negative_fraction,
                         other_same_condition=run.train.negatives_same_condition)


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

    def __init__(self, run: TrainingRun) -> None:
        self.sampler = RelabelledSampler(run.train_data, relabel_config(run), seed=run.config.core.seed * 1009 + 2)
        value_cfg = run.config["value"].config
        self.n_step, self.gamma = int(getattr(value_cfg, "n_step", 1)), float(getattr(value_cfg, "gamma", 0.99))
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
    encoder, value, affordance = (run.components[k] for k in ("encoder", "value", "affordance"))
    train = run.train
    gen = run.generator(2)
    codes = cache_codes(encoder, run.train_data.rgb)
    batches = IQLBatches(run)
    params = [*encoder.finetune_parameters(), *value.trainable_parameters(), *affordance.parameters()]
    # foreach: one fused update over all tensors; the per-tensor loop costs more than the maths here
    optimiser = torch.optim.AdamW(params, lr=train.lr, weight_decay=train.weight_decay, foreach=True)
    modules = {"encoder": encoder, "value": value, "affordance": affordance}
    state = LoopState(modules, optimiser, gen, sampler=batches.sampler)
    for m in modules.values():
        m.train()

    def update(step: int) -> dict[str, float]:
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
        optimiser.zero_grad(set_to_none=True)
        (loss_iql + loss_aff).backward()
        optimiser.step()
        value.soft_update_targets()  # Algorithm 1, line 7
        return {**m_iql, **m_aff}

    metrics = run_updates(run, 2, train.stage2_steps, state, update)
    for m in modules.values():
        m.eval()
    return {f"stage2_{k}": v for k, v in metrics.items()}
