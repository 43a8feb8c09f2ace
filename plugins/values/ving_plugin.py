"""Registers the ViNG value function (temporal distance and relative pose, with its waypoint controller)."""

from __future__ import annotations

from scaleframe_plugins.values.ving import ViNG, ViNGConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("value", "ving", ViNGConfig, ViNG,
                      "ViNG: regressed temporal distance and odometry relative pose; waypoint controller")]
