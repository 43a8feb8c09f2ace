"""Registers the built-in place recognizers."""

from __future__ import annotations

from scaleframe_plugins.place.colour import ColourPlace, ColourPlaceConfig
from scaleframe_plugins.place.contrastive import ContrastivePlace, ContrastivePlaceConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("place", "contrastive", ContrastivePlaceConfig, ContrastivePlace,
                  "CNN on the top of the frame, GeM; InfoNCE on odometry positives and verified loop closures"),
        Component("place", "colour", ColourPlaceConfig, ColourPlace,
                  "the top of the frame as a small normalised colour image (no weights)"),
    ]
