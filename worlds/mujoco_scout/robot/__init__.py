"""The AgileX Scout mini as an MJCF entity (see README.md for its dimensions and sources)."""

from scaleframe_worlds.mujoco_scout.robot.scout_mini import SCOUT_MINI, ScoutMini, ScoutMiniSpec

__all__ = ["SCOUT_MINI", "ScoutMini", "ScoutMiniSpec"]
