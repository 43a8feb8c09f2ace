"""A small plugin of toy components for configuration tests (registered with load_plugins(extra=...))."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from scaleframe import Component, hookimpl
from scaleframe.components import ComponentConfig, MethodConfig


class ToyWorldConfig(ComponentConfig):
    scale: float = Field(1.0, gt=0)
    world_seed: int = 0
    lighting: Literal["morning", "afternoon", "dusk"] = "morning"


class ToyPlannerConfig(ComponentConfig):
    samples: int = Field(256, ge=1)
    horizon: int = Field(4, ge=1)
    noise: list[float] = [1.0, 0.5]


class ToyMethodConfig(MethodConfig):
    components: dict[str, str] = {"planner": "toy-planner", "world": "toy-world"}
    overrides: dict[str, dict[str, object]] = {"planner": {"samples": 16}}


class ToyWorld:
    """The World protocol's members and nothing more (no teleoperation, no ground truth)."""

    observation_space = action_space = None

    def __init__(self, config: ToyWorldConfig) -> None:
        self.config, self.control_rate_hz = config, 5.0

    def reset(self, seed=None, options=None):
        raise NotImplementedError("the toy world is built, never driven")

    def step(self, action):
        raise NotImplementedError("the toy world is built, never driven")

    def close(self) -> None:
        pass


class ToyPlanner:
    def __init__(self, config: ToyPlannerConfig) -> None:
        self.config = config

    def plan(self, cost, horizon, code_dim, generator, warm_start=None):  # the Planner protocol's member
        raise NotImplementedError("the toy planner is built, never asked to plan")


class ToyPlugin:
    @hookimpl
    def scaleframe_components(self) -> list[Component]:
        return [
            Component("world", "toy-world", ToyWorldConfig, ToyWorld, "a toy world"),
            Component("planner", "toy-planner", ToyPlannerConfig, ToyPlanner, "a toy planner"),
            Component("planner", "toy-other", ToyPlannerConfig, ToyPlanner, "another"),
            Component("method", "toy-method", ToyMethodConfig, lambda c: c, "a toy method"),
        ]
