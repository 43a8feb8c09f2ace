"""The ``mujoco-scout`` plugin: the three simulated scenarios as ``world`` components.

Importing this module is cheap: it imports the settings model only; MuJoCo and the scenario are
loaded when a world is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig

from scaleframe.components import Component
from scaleframe.hookspecs import hookimpl

DESCRIPTIONS = {
    "garden": "simulated Scout mini in a 270 x 50 m park with winding paths (MuJoCo)",
    "office_park": "simulated Scout mini among office blocks, 150 x 100 m, shuttle bus (MuJoCo)",
    "plaza": "simulated Scout mini on a 200 x 150 m city plaza, shuttle bus (MuJoCo)",
}


class ScoutWorldFactory:
    """Builds one scenario's environment from its config; also draws its top-down map."""

    def __init__(self, scenario: str) -> None:
        self.scenario = scenario

    def __call__(self, config: ScoutWorldConfig) -> Any:
        from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

        return ScoutMiniEnv(self.scenario, config)

    def top_down(self, config: ScoutWorldConfig, px_per_m: float | None = None) -> Any:
        """``uint8 [H, W, 3]`` BGR picture of the layout (no model is compiled)."""
        from scaleframe_worlds.mujoco_scout.layout import make_layout
        from scaleframe_worlds.mujoco_scout.topdown import TopDownMap

        layout = make_layout(self.scenario, config.scale, config.world_seed)
        return TopDownMap(layout, px_per_m).image()

    def top_down_trajectories(self, config: ScoutWorldConfig, trajectories: Sequence[Sequence[Sequence[float]]],
                              colors: Sequence[tuple[int, int, int]], px_per_m: float | None = None) -> Any:
        """The top-down picture (BGR) with each trajectory (poses x, y[, yaw]) drawn in its BGR colour."""
        from scaleframe_worlds.mujoco_scout.layout import make_layout
        from scaleframe_worlds.mujoco_scout.topdown import TopDownMap

        view = TopDownMap(make_layout(self.scenario, config.scale, config.world_seed), px_per_m)
        img = view.image()
        for poses, color in zip(trajectories, colors, strict=True):
            if len(poses) > 1:
                view.draw_trajectory(img, poses, color)
        return img


@hookimpl
def scaleframe_components() -> list[Component]:
    return [Component("world", name, ScoutWorldConfig, ScoutWorldFactory(name), description)
            for name, description in DESCRIPTIONS.items()]
