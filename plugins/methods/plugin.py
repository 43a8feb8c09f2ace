"""Registers the built-in methods: named compositions of components."""

from __future__ import annotations

from scaleframe.components import Component, MethodConfig, method_composition
from scaleframe.hookspecs import hookimpl


class ScaleMethodConfig(MethodConfig):
    """SCALE: VQ-VAE encoder, IQL, GRU affordance model, RND novelty and the MPPI planner."""

    components: dict[str, str] = {"encoder": "vqvae", "value": "iql", "affordance": "cvae-gru",
                                  "novelty": "rnd", "planner": "mppi"}


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("method", "scale", ScaleMethodConfig, method_composition,
                      "SCALE: vqvae + iql + cvae-gru + rnd + mppi, with localization recovery")]
