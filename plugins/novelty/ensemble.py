"""Ensemble disagreement on latents (the deep-ensemble alternative the paper cites in Sec. III-D).

M small predictors learn the same fixed random function of the (normalised) latent, each from its
own initialisation and its own bootstrap minibatches. Where training latents are dense they all
agree with the target, hence with each other; away from them each extrapolates differently.
Novelty = the variance across members, averaged over the output dimensions. Learning a random
function (rather than, say, the next latent) keeps the estimator free of any dynamics assumption.
"""

from __future__ import annotations

import torch
from pydantic import Field
from scaleframe_plugins.nets import mlp
from scaleframe_plugins.novelty.fitting import RunningNorm, fit_minibatches
from torch import nn

from scaleframe.components import ComponentConfig


class EnsembleConfig(ComponentConfig):
    latent_dim: int = Field(128, ge=1)
    members: int = Field(5, ge=2)
    hidden: int = Field(128, ge=1)
    layers: int = Field(2, ge=1)
    output_dim: int = Field(32, ge=1, description="size of the random function the members learn")
    clip: float = Field(5.0, gt=0.0)
    steps: int = Field(3000, ge=1)
    batch_size: int = Field(128, ge=1)
    lr: float = Field(1e-3, gt=0.0)


def ensemble_disagreement(predictions: torch.Tensor) -> torch.Tensor:
    """Variance across members, mean over outputs: ``[M, B, O]`` -> ``[B]``."""
    return predictions.var(dim=0, unbiased=False).mean(-1)


class EnsembleNovelty(nn.Module):
    def __init__(self, config: EnsembleConfig) -> None:
        super().__init__()
        self.config = config
        self.latent_dim = config.latent_dim
        self.fit_steps = config.steps  # stage 3 reports their rate (FitsInSteps)
        d = config.latent_dim
        self.norm = RunningNorm(d, config.clip)
        self.target = mlp(d, config.hidden, config.output_dim, 1, nn.Tanh).requires_grad_(False)
        self.members = nn.ModuleList(mlp(d, config.hidden, config.output_dim, config.layers)
                                     for _ in range(config.members))

    def _predict(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(x) for m in self.members])  # [M, B, O]

    def fit(self, latents: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, float]:
        cfg = self.config
        latents = latents.detach()

        def loss(batch: torch.Tensor) -> torch.Tensor:
            # each member sees its own bootstrap resample of the batch
            x = self.norm(batch)
            picks = torch.randint(0, x.shape[0], (cfg.members, x.shape[0]), generator=generator)
            target = self.target(x)
            errors = [(m(x[p]) - target[p]).pow(2).mean() for m, p in zip(self.members, picks, strict=True)]
            return torch.stack(errors).sum()

        metrics = fit_minibatches(list(self.members.parameters()), latents, loss, cfg.steps, cfg.batch_size,
                                  cfg.lr, generator, before_step=self.norm.update)
        return metrics

    @torch.no_grad()
    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        return ensemble_disagreement(self._predict(self.norm(z)))
