"""Stage 1 of Algorithm 1: pretrain the VQ-VAE encoder phi(z | s) by L_vqvae, with illumination augmentation.

The encoder component must provide ``preprocess``, ``augment``, ``reconstruct``,
``stage1_parameters`` and (optionally) ``restart_dead_codes``/``sync_code_embedding``, as
:class:`scaleframe_plugins.encoders.vqvae.VQVAEEncoder` does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scaleframe_plugins.encoders.vqvae import vqvae_loss

from scaleframe.training.run import LoopState, TrainingRun, run_updates


def train_stage1(run: TrainingRun) -> dict[str, float]:
    encoder = run.components["encoder"]
    cfg, train = encoder.config, run.train
    gen = run.generator(1)
    rgb = torch.from_numpy(run.train_data.rgb)
    optimiser = torch.optim.AdamW(encoder.stage1_parameters(), lr=train.lr, weight_decay=train.weight_decay)
    usage = torch.zeros(cfg.codebook_size)  # code use since the last dead-code restart
    state = LoopState({"encoder": encoder}, optimiser, gen, {"usage": usage})
    encoder.train()

    def update(step: int) -> dict[str, float]:
        idx = torch.randint(0, rgb.shape[0], (train.batch_size,), generator=gen)
        x_in, x_target = encoder.augment(encoder.preprocess(rgb[idx]), gen)
        x_hat, z_e, e, codes = encoder.reconstruct(x_in)
        loss, parts = vqvae_loss(x_target, x_hat, z_e, e, cfg.commitment)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        usage.add_(torch.bincount(codes.flatten(), minlength=cfg.codebook_size).float())
        if cfg.dead_code_restart_every and (step + 1) % cfg.dead_code_restart_every == 0:
            encoder.restart_dead_codes(z_e, usage, gen)
            usage.zero_()
        probs = torch.bincount(codes.flatten(), minlength=cfg.codebook_size).float() / codes.numel()
        perplexity = torch.exp(-(probs * (probs + 1e-10).log()).sum())
        parts["perplexity"] = perplexity
        return {"loss": loss.item(), **{k: v.item() for k, v in parts.items()}}

    metrics = run_updates(run, 1, train.stage1_steps, state, update)
    encoder.eval()
    encoder.sync_code_embedding()  # the head starts stage 2 from the trained codebook
    frames = run.heldout_data.rgb if run.heldout_data is not None else run.train_data.rgb
    if train.reconstructions:
        save_reconstructions(encoder, frames, run.out / "reconstructions.png", train.reconstructions)
    return {f"stage1_{k}": v for k, v in metrics.items()}


@torch.no_grad()
def save_reconstructions(encoder: torch.nn.Module, frames: np.ndarray, path: Path, count: int) -> None:
    """A PNG for a person: originals on top, reconstructions below, evenly spaced frames, 2x enlarged."""
    import cv2

    pick = np.linspace(0, len(frames) - 1, min(count, len(frames))).astype(int)
    x = encoder.preprocess(torch.from_numpy(frames[pick]))
    x_hat = encoder.reconstruct(x)[0].clamp(-1.0, 1.0)
    to_img = lambda t: ((t.permute(0, 2, 3, 1).numpy() + 1.0) * 127.5).round().astype(np.uint8)  # noqa: E731
    rows = [np.concatenate(list(to_img(x)), axis=1), np.concatenate(list(to_img(x_hat)), axis=1)]
    grid = np.concatenate(rows)
    grid = cv2.resize(grid, (grid.shape[1] * 2, grid.shape[0] * 2), interpolation=cv2.INTER_NEAREST)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
