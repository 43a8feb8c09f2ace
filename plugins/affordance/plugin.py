"""Registers the built-in affordance models."""

from __future__ import annotations

from scaleframe_plugins.affordance.cvae import CVAEConfig, cvae_gru, cvae_single

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("affordance", "cvae-gru", CVAEConfig, cvae_gru,
                  "conditional VAE with VIB, FiLM decoder and a GRU over the last H latents (SCALE)"),
        Component("affordance", "cvae", CVAEConfig, cvae_single,
                  "the same conditional VAE on the current latent only (the w/o RNN ablation)"),
    ]
