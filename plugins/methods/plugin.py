"""Registers the built-in methods: named compositions of components."""

from __future__ import annotations

from scaleframe.components import Component, MethodConfig
from scaleframe.hookspecs import hookimpl


class ScaleMethodConfig(MethodConfig):
    """SCALE: VQ-VAE encoder, IQL, GRU affordance model, RND novelty and the MPPI planner."""

    components: dict[str, str] = {"encoder": "vqvae", "value": "iql", "affordance": "cvae-gru",
                                  "novelty": "rnd", "planner": "mppi"}


def _no_object(config: ScaleMethodConfig) -> ScaleMethodConfig:
    return config  # a method is a composition: the core reads its config and never builds it


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("method", "scale", ScaleMethodConfig, _no_object,
                      "SCALE: vqvae + iql + cvae-gru + rnd + mppi, with localization recovery")]
