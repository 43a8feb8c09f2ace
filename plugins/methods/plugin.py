"""Registers the built-in methods: named compositions of components."""

from __future__ import annotations

from typing import Any

from scaleframe.components import Component, MethodConfig, method_composition
from scaleframe.hookspecs import hookimpl


class ScaleMethodConfig(MethodConfig):
    """SCALE: VQ-VAE encoder, IQL, GRU affordance model, RND novelty and the MPPI planner, driven
    along the route by the relative-pose controller (``scale-awr``: by the paper's AWR policy); the
    goal image looked up on the map by the contrastive place recognizer (``scale-vloc``: by V)."""

    components: dict[str, str] = {"encoder": "vqvae", "value": "iql", "affordance": "cvae-gru",
                                  "novelty": "rnd", "planner": "mppi", "controller": "pose",
                                  "place": "contrastive"}
    # the goal image and every frame placed by the place recognizer; lost also where the ground just
    # ahead is unlike the ground the data drove on (with a controller that models the ground)
    overrides: dict[str, dict[str, Any]] = {
        "navigation": {"goal_lookup": "place", "belief_likelihood": "place", "lost_ground_quantile": 0.99}}


class ScaleVlocMethodConfig(ScaleMethodConfig):
    """SCALE localizing as the paper does: by V, the goal image and every frame (the place
    recognizer unused), lost by V alone."""

    overrides: dict[str, dict[str, Any]] = {}


class ScaleAwrMethodConfig(ScaleMethodConfig):
    """SCALE as the paper drives it: the AWR policy on the IQL critic toward a waypoint V picks."""

    components: dict[str, str] = {**ScaleMethodConfig().components, "controller": "policy"}


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("method", "scale", ScaleMethodConfig, method_composition,
                      "SCALE: vqvae + iql + cvae-gru + rnd + mppi, pose controller, with localization recovery"),
            Component("method", "scale-awr", ScaleAwrMethodConfig, method_composition,
                      "SCALE driven by the paper's AWR policy (controller policy)"),
            Component("method", "scale-vloc", ScaleVlocMethodConfig, method_composition,
                      "SCALE looking the goal image up by V, as the paper (not by the place recognizer)")]
