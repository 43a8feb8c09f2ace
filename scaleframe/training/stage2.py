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
                         negative_fraction=run.train.negative_fraction)


def train_stage2(run: TrainingRun) -> dict[str, float]:
    encoder, value, affordance = (run.components[k] for k in ("encoder", "value", "affordance"))
    train = run.train
    gen = run.generator(2)
    codes = cache_codes(encoder, run.train_data.rgb)
    sampler = RelabelledSampler(run.train_data, relabel_config(run), seed=run.config.core.seed * 1009 + 2)
    params = [*encoder.finetune_parameters(), *value.trainable_parameters(), *affordance.parameters()]
    optimiser = torch.optim.AdamW(params, lr=train.lr, weight_decay=train.weight_decay)
    modules = {"encoder": encoder, "value": value, "affordance": affordance}
    state = LoopState(modules, optimiser, gen, sampler=sampler)
    for m in modules.values():
        m.train()

    def update(step: int) -> dict[str, float]:
        b = sampler.sample(train.batch_size)
        # phi fine-tuned through Q only: z_t and z_g keep their graph, the rest is detached
        z_t = encoder.latent_from_codes(codes[b["t"]])
        z_g = encoder.latent_from_codes(codes[b["goal"]])
        with torch.no_grad():
            z_next = encoder.latent_from_codes(codes[b["t_next"]])
            n, h = b["history"].shape
            history = encoder.latent_from_codes(codes[b["history"].flatten()]).view(n, h, -1)
        loss_iql, m_iql = value.loss(z_t, z_g, z_next, b["action"], b["reward"], b["terminal"], b["negative"])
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
