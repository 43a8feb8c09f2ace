"""The ``mujoco-scout`` plugin: the three simulated scenarios as ``world`` components.

Importing this module is cheap: it imports the settings model only; MuJoCo and the scenario are
loaded when a world is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig

from scaleframe.components import Component
from scaleframe.errors import ConfigError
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

    def preflight(self, config: ScoutWorldConfig) -> None:
        """What can be refused before the world is built, in a moment: a missing GL library."""
        from scaleframe_worlds.mujoco_scout import check_gl_library

        check_gl_library()

    def top_down(self, config: ScoutWorldConfig, px_per_m: float | None = None,
                 trials: Sequence[tuple[str, Sequence[float], Sequence[float]]] = ()) -> Any:
        """``uint8 [H, W, 3]`` BGR picture of the layout, framed with axes in metres, a scale bar and a
        legend; ``trials`` (label, start, goal) are drawn as start and goal markers. No model is compiled."""
        from scaleframe_worlds.mujoco_scout.layout import make_layout
        from scaleframe_worlds.mujoco_scout.topdown import TopDownFigure, TopDownMap

        layout = make_layout(self.scenario, config.scale, config.world_seed)
        w, h = layout.size
        for _, start, goal in trials:
            for what, pose in (("start", start), ("goal", goal)):
                if abs(float(pose[0])) > w / 2 or abs(float(pose[1])) > h / 2:
                    raise ConfigError(
                        f"a trial's {what} ({float(pose[0]):.1f}, {float(pose[1]):.1f}) lies outside {self.scenario} "
                        f"at world.scale {config.scale:g} (|x| <= {w / 2:g} m, |y| <= {h / 2:g} m); draw the trials "
                        "with the world settings they were made with (--set world.scale=...)")
        title = (f"{self.scenario}, world.scale {config.scale:g}, world.world_seed {config.world_seed}: "
                 "x, y in metres, origin at the centre")
        return TopDownFigure(TopDownMap(layout, px_per_m), title).image(trials)

    def path_samples(self, config: ScoutWorldConfig, spacing_m: float = 1.0) -> Any:
        """The path network as points every ``spacing_m`` along each footpath and road, with the
        unit direction of travel there: ``float64 [N, 4]`` (x, y, dx, dy), in m. No model is compiled."""
        import numpy as np
        from scaleframe_worlds.mujoco_scout.layout import make_layout

        out = []
        for line in make_layout(self.scenario, config.scale, config.world_seed).paths:
            pts = np.asarray(line.points, dtype=np.float64)
            if line.closed:
                pts = np.vstack([pts, pts[:1]])
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                length = float(np.hypot(*(b - a)))
                if length <= 0:
                    continue
                d = (b - a) / length
                s = np.arange(spacing_m / 2, length, spacing_m)
                out.append(np.column_stack([a + s[:, None] * d, np.broadcast_to(d, (len(s), 2))]))
        return np.concatenate(out) if out else np.zeros((0, 4))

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
