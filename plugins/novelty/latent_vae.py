"""VAE reconstruction error on latents (the CVAE-style novelty the paper cites, Rezaeifar et al.).

A small VAE is fitted to the normalised training latents; novelty is how badly it reconstructs a
latent from its posterior mean: familiar latents lie on the manifold it learned.
"""

from __future__ import annotations

import torch
from pydantic import Field
from scaleframe_plugins.nets import mlp
from scaleframe_plugins.novelty.fitting import RunningNorm, fit_minibatches
from torch import nn

from scaleframe.components import ComponentConfig


class LatentVAEConfig(ComponentConfig):
    latent_dim: int = Field(128, ge=1)
    code_dim: int = Field(16, ge=1, description="bottleneck size; small, so novel latents reconstruct badly")
    hidden: int = Field(256, ge=1)
    layers: int = Field(2, ge=1)
    beta: float = Field(0.1, ge=0.0, description="KL weight")
    clip: float = Field(5.0, gt=0.0)
    steps: int = Field(3000, ge=1)
    batch_size: int = Field(128, ge=1)
    lr: float = Field(1e-3, gt=0.0)


def vae_reconstruction_novelty(x: torch.Tensor, x_hat: torch.Tensor) -> torch.Tensor:
    """||x - x_hat||^2 per row."""
    return (x - x_hat).pow(2).sum(-1)


class LatentVAENovelty(nn.Module):
    def __init__(self, config: LatentVAEConfig) -> None:
        super().__init__()
        self.config = config
        self.latent_dim = config.latent_dim
        self.fit_steps = config.steps  # stage 3 reports their rate (FitsInSteps)
        d = config.latent_dim
        self.norm = RunningNorm(d, config.clip)
        self.encoder = mlp(d, config.hidden, 2 * config.code_dim, config.layers)
        self.decoder = mlp(config.code_dim, config.hidden, d, config.layers)

    def fit(self, latents: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, float]:
        cfg = self.config

        def loss(batch: torch.Tensor) -> torch.Tensor:
            x = self.norm(batch)
            mu, log_var = self.encoder(x).chunk(2, dim=-1)
            log_var = log_var.clamp(-10.0, 4.0)
            u = mu + torch.randn(mu.shape, generator=generator) * (0.5 * log_var).exp()
            kl = 0.5 * (mu.pow(2) + log_var.exp() - 1.0 - log_var).sum(-1)
            return (vae_reconstruction_novelty(x, self.decoder(u)) + cfg.beta * kl).mean()

        params = [*self.encoder.parameters(), *self.decoder.parameters()]
        return fit_minibatches(params, latents.detach(), loss,
                               cfg.steps, cfg.batch_size, cfg.lr, generator, before_step=self.norm.update)

    @torch.no_grad()
    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        x = self.norm(z)
        mu, _ = self.encoder(x).chunk(2, dim=-1)
        return vae_reconstruction_novelty(x, self.decoder(mu))
