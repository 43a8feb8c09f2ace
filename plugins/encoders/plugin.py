"""Registers the built-in encoders."""

from __future__ import annotations

from scaleframe_plugins.encoders.vqvae import VQVAEConfig, VQVAEEncoder

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("encoder", "vqvae", VQVAEConfig, VQVAEEncoder,
                      "VQ-VAE trunk (frozen after stage 1) + head to a LayerNorm latent (SCALE)")]
