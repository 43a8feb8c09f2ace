"""Registers the built-in local controllers."""

from __future__ import annotations

from scaleframe_plugins.controllers.policy import PolicyController, PolicyControllerConfig
from scaleframe_plugins.controllers.pose import PoseController, PoseControllerConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("controller", "pose", PoseControllerConfig, PoseController,
                  "relative pose of the route's next nodes from latent pairs (odometry-supervised), pure pursuit"),
        Component("controller", "policy", PolicyControllerConfig, PolicyController,
                  "the value function's own policy toward the waypoint V picks (SCALE's AWR, ViNG's controller)"),
    ]
