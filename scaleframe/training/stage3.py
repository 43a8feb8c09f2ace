"""Stage 3 of Algorithm 1 by default: fit the novelty estimator f_omega on the frozen latents of the training data.

It needs only the kinds' own protocols: ``Encoder.encode`` and ``NoveltyEstimator.fit`` /
``novelty`` (:mod:`scaleframe.interfaces`); an estimator that is also
:class:`~scaleframe.interfaces.FitsInSteps` has its update rate reported.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from scaleframe.boundary import calling
from scaleframe.interfaces import FitsInSteps
from scaleframe.training.run import TrainingRun


@torch.no_grad()
def latents_of(encoder: torch.nn.Module, rgb: np.ndarray, batch_size: int = 256) -> torch.Tensor:
    """z for every frame (``uint8 [N, H, W, 3]`` -> ``[N, D]``), in batches, the encoder in eval mode."""
    encoder.eval()
    return torch.cat([encoder.encode(torch.from_numpy(rgb[i:i + batch_size])) for i in range(0, len(rgb), batch_size)])


def train_stage3(run: TrainingRun) -> dict[str, float]:
    """Short and deterministic: an interrupted stage 3 simply runs again from its start."""
    encoder, novelty = run.components["encoder"], run.components["novelty"]
    latents = latents_of(encoder, run.train_data.rgb)
    began = time.perf_counter()
    if isinstance(novelty, torch.nn.Module):
        novelty.train()
    info = run.config["novelty"].info if "novelty" in run.config else None
    with calling(info, "fit()"):
        fit = novelty.fit(latents, generator=run.generator(3))
    if isinstance(novelty, torch.nn.Module):
        novelty.eval()
    seconds = time.perf_counter() - began
    steps = float(novelty.fit_steps) if isinstance(novelty, FitsInSteps) else 0.0
    rate = steps / seconds if seconds else 0.0
    run.timings["stage3"] = {"steps": steps, "seconds": seconds, "steps_per_s": rate}
    out = {f"stage3_{k}": float(v) for k, v in fit.items()}
    out["novelty_train_mean"] = novelty.novelty(latents).mean().item()
    if run.heldout_data is not None:
        out["novelty_heldout_mean"] = novelty.novelty(latents_of(encoder, run.heldout_data.rgb)).mean().item()
    return out
