"""Registers the built-in value functions."""

from __future__ import annotations

from scaleframe_plugins.values.iql import IQL, IQLConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("value", "iql", IQLConfig, IQL,
                      "implicit Q-learning: twin Q, expectile V, AWR policy on latents (SCALE, ReViND)")]
