"""Registers the planners: ``mppi`` (default), ``cem``, ``random``."""

from __future__ import annotations

from scaleframe_plugins.planners.sampling import (
    CEMConfig,
    CEMPlanner,
    MPPIConfig,
    MPPIPlanner,
    RandomShootingConfig,
    RandomShootingPlanner,
)

from scaleframe import Component, hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [
        Component("planner", "mppi", MPPIConfig, MPPIPlanner, "model predictive path integral (SCALE)"),
        Component("planner", "cem", CEMConfig, CEMPlanner, "cross-entropy method"),
        Component("planner", "random", RandomShootingConfig, RandomShootingPlanner,
                  "random shooting from the prior"),
    ]
