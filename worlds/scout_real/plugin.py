"""The ``scout-real`` world component. Importing this needs neither python-can nor a robot."""

from __future__ import annotations

from typing import Any

from scaleframe_worlds.scout_real.config import ScoutRealConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


def build_world(config: ScoutRealConfig) -> Any:
    """Open the CAN bus and the camera; ``reset()`` then puts the robot in command mode."""
    from scaleframe_worlds.scout_real.world import ScoutRealWorld

    return ScoutRealWorld(config)


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("world", "scout-real", ScoutRealConfig, build_world,
                      "the real AgileX Scout mini over CAN (protocol v2) with a camera")]
