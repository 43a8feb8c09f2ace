"""Registers the built-in novelty estimators."""

from __future__ import annotations

from scaleframe_plugins.novelty.ensemble import EnsembleConfig, EnsembleNovelty
from scaleframe_plugins.novelty.latent_vae import LatentVAEConfig, LatentVAENovelty
from scaleframe_plugins.novelty.rnd import RNDConfig, RNDNovelty

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("novelty", "rnd", RNDConfig, RNDNovelty, "random network distillation on latents (SCALE)"),
        Component("novelty", "ensemble", EnsembleConfig, EnsembleNovelty,
                  "disagreement of an ensemble learning one random function of the latent"),
        Component("novelty", "cvae", LatentVAEConfig, LatentVAENovelty,
                  "reconstruction error of a latent VAE"),
    ]
