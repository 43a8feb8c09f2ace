"""Random network distillation on latents: T(z) = ||f_bar(z) - f_omega(z)||^2 (SCALE Sec. III-D, Eq. 6)."""

from __future__ import annotations

import math

import torch
from pydantic import Field
from scaleframe_plugins.nets import mlp
from scaleframe_plugins.novelty.fitting import RunningNorm, fit_minibatches
from torch import nn

from scaleframe.components import ComponentConfig


class RNDConfig(ComponentConfig):
    """As in the official SCALE code: target 128 -> 256 x 4 (LeakyReLU), predictor that plus two
    layers, inputs clipped to +-5."""

    latent_dim: int = Field(128, ge=1)
    hidden: int = Field(256, ge=1)
    target_layers: int = Field(4, ge=1)
    extra_predictor_layers: int = Field(2, ge=0)
    clip: float = Field(5.0, gt=0.0)
    steps: int = Field(3000, ge=1, description="fitting steps in stage 3")
    batch_size: int = Field(128, ge=1)
    lr: float = Field(3e-4, gt=0.0)


def rnd_novelty(target_out: torch.Tensor, predictor_out: torch.Tensor) -> torch.Tensor:
    """Eq. 6: T(z) = ||f_bar(z) - f_omega(z)||_2^2 per row."""
    return (target_out - predictor_out).pow(2).sum(-1)


def _orthogonal(module: nn.Module) -> None:
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, gain=math.sqrt(2.0))
            nn.init.zeros_(layer.bias)


class RNDNovelty(nn.Module):
    """f_bar (frozen, random) and f_omega (trained to match it on the training latents)."""

    def __init__(self, config: RNDConfig) -> None:
        super().__init__()
        self.config = config
        self.latent_dim = config.latent_dim
        self.fit_steps = config.steps  # stage 3 reports their rate (FitsInSteps)
        d, h = config.latent_dim, config.hidden
        self.norm = RunningNorm(d, config.clip)
        self.target = mlp(d, h, h, config.target_layers - 1, nn.LeakyReLU).requires_grad_(False)
        self.predictor = mlp(d, h, h, config.target_layers - 1 + config.extra_predictor_layers, nn.LeakyReLU)
        _orthogonal(self.target)
        _orthogonal(self.predictor)

    def _error(self, z: torch.Tensor) -> torch.Tensor:
        x = self.norm(z)
        return rnd_novelty(self.target(x), self.predictor(x))

    def fit(self, latents: torch.Tensor, generator: torch.Generator | None = None) -> dict[str, float]:
        latents = latents.detach()
        cfg = self.config
        return fit_minibatches(list(self.predictor.parameters()), latents, lambda z: self._error(z).mean(),
                               cfg.steps, cfg.batch_size, cfg.lr, generator, before_step=self.norm.update)

    @torch.no_grad()
    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        return self._error(z)
