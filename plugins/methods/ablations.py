"""SCALE without recovery and the ablations of the paper's Table II, as methods.

Each is SCALE with one part taken away: no recovery at all (``scale-norecovery``; ``scale-no-affordance``
imagines nothing, which is the same loop), no GRU over the history (the ``cvae`` affordance), or no
novelty term in the recovery cost. A method without recovery, when lost, takes its best node anyway
and follows the route from there, as ReViND and ViNG do.
"""

from __future__ import annotations

from typing import Any

from scaleframe_plugins.methods.plugin import ScaleMethodConfig

from scaleframe.components import Component, method_composition
from scaleframe.hookspecs import hookimpl

_NO_GRU = {**ScaleMethodConfig().components, "affordance": "cvae"}


class NoRecoveryConfig(ScaleMethodConfig):
    """SCALE w/o recovery: the same networks, lost means best node anyway."""

    takes_away: dict[str, dict[str, Any]] = {"recovery": {"enabled": False}}


class NoAffordanceConfig(ScaleMethodConfig):
    """w/o affordance: no imagined trajectories, hence no recovery (Table II, last row)."""

    takes_away: dict[str, dict[str, Any]] = {"recovery": {"enabled": False}}


class NoRnnNoRndConfig(ScaleMethodConfig):
    """w/o RNN and RND: the affordance sees only the current latent; the cost has no novelty term."""

    components: dict[str, str] = _NO_GRU
    takes_away: dict[str, dict[str, Any]] = {"recovery": {"weight_novelty": 0.0}}


class NoRndConfig(ScaleMethodConfig):
    """w/o RND: the GRU affordance, but a recovery cost without the novelty term."""

    takes_away: dict[str, dict[str, Any]] = {"recovery": {"weight_novelty": 0.0}}


class NoRnnConfig(ScaleMethodConfig):
    """w/o RNN: the affordance sees only the current latent; the cost keeps the novelty term."""

    components: dict[str, str] = _NO_GRU


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("method", "scale-norecovery", NoRecoveryConfig, method_composition, "SCALE without recovery"),
        Component("method", "scale-no-affordance", NoAffordanceConfig, method_composition,
                  "ablation: no imagined trajectories (no recovery)"),
        Component("method", "scale-no-rnn-rnd", NoRnnNoRndConfig, method_composition,
                  "ablation: affordance without GRU, cost without novelty"),
        Component("method", "scale-no-rnd", NoRndConfig, method_composition, "ablation: cost without novelty"),
        Component("method", "scale-no-rnn", NoRnnConfig, method_composition, "ablation: affordance without GRU"),
    ]
