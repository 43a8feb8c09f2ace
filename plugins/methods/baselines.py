"""The baselines of the paper's Table I as methods: ViNG and ReViND.

Both navigate with the same topological map, localization and route search as SCALE and have no
recovery: when lost, they take their best node anyway and follow the route from there.

The bundle holds weights for every kind (encoder, value, affordance, novelty), so each baseline
still names an affordance model and a novelty estimator. Without recovery neither is used at
deployment: the affordance model is left untrained, the novelty estimator is fitted in stage 3 as
usual (it costs seconds and keeps the held-out diagnostics comparable).
"""

from __future__ import annotations

from typing import Any

from scaleframe.components import Component, MethodConfig, method_composition
from scaleframe.hookspecs import hookimpl


class ViNGMethodConfig(MethodConfig):
    """ViNG: SCALE's VQ-VAE encoder, the ``ving`` distance and pose regressor and its waypoint
    controller, no recovery. ``cvae-gru``, ``rnd`` and ``mppi`` only complete the bundle (unused)."""

    components: dict[str, str] = {"encoder": "vqvae", "value": "ving", "affordance": "cvae-gru",
                                  "novelty": "rnd", "planner": "mppi", "controller": "policy"}
    takes_away: dict[str, dict[str, Any]] = {"recovery": {"enabled": False}}


class ReViNDMethodConfig(MethodConfig):
    """ReViND: IQL on the absolute goal embedding with a conv encoder trained from scratch by Q,
    expectile 0.9 and AWR temperature 1 (its paper's settings), no recovery. Its paper's goal is
    GPS-polar; as in SCALE's comparison it gets the image goal and negative sampling.
    ``cvae-gru``, ``rnd`` and ``mppi`` only complete the bundle (unused)."""

    components: dict[str, str] = {"encoder": "conv", "value": "iql", "affordance": "cvae-gru",
                                  "novelty": "rnd", "planner": "mppi", "controller": "policy"}
    overrides: dict[str, dict[str, Any]] = {
        # ReViND is one-step IQL (Eq. 1 as printed), whatever scaleframe's own IQL default is
        "value": {"goal_embedding": "absolute", "expectile": 0.9, "inverse_temperature": 1.0, "n_step": 1}}
    takes_away: dict[str, dict[str, Any]] = {"recovery": {"enabled": False}}


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("method", "ving", ViNGMethodConfig, method_composition,
                  "ViNG: vqvae + temporal-distance/pose regression + waypoint controller, no recovery"),
        Component("method", "revind", ReViNDMethodConfig, method_composition,
                  "ReViND: conv from scratch + IQL with absolute goal embedding, no recovery"),
    ]
