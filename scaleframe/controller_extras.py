"""What a local controller (:class:`scaleframe.interfaces.Controller`) may offer beyond its
protocol, each member declared as a protocol of its own: the code that uses a member checks for it
with ``isinstance`` and calls it. :mod:`scaleframe.interfaces` re-exports them; they live here,
importing nothing of scaleframe, so that the configuration can check a controller's class too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class TakesPoseSource(Protocol):
    """A controller that estimates where its targets are and can drive on poses given instead.
    Only the ``oracle-pose`` diagnostic calls it, with the simulator's truth, to measure the
    controller's driving apart from its estimates. Optional."""

    def use_pose_source(self, source: Callable[[list[int]], np.ndarray] | None) -> None:
        """From now on drive on ``source(ids) -> float [K, 3]``, the targets' (dx, dy, dyaw) in the
        robot's frame (ids as ``ControlInput.ahead_ids``, -1 the goal image); None: its own estimates."""
        ...


@runtime_checkable
class ClearsCommands(Protocol):
    """A controller that checks a command it did not choose against what it sees blocked: the
    navigator passes recovery's command through it, so that recovery and the route's driving share
    one picture of what is in the way. Optional."""

    def cleared(self, rgb: np.ndarray, odom: tuple[float, float, float] | None, action: np.ndarray) -> np.ndarray:
        """``float32 [2]``: ``action`` (v, w) where it passes clear of what frame ``rgb`` shows
        blocked (and what was), else the nearest clear command toward where it led."""
        ...


@runtime_checkable
class ModelsGround(Protocol):
    """A controller that models the ground the data drove on. The navigator counts the robot as
    lost while the ground just ahead is above its calibrated threshold
    (``navigation.lost_ground_quantile``). Optional."""

    def ground_novelty(self, rgb: np.ndarray) -> float:
        """``uint8 [S, S, 3]`` -> larger where the ground just ahead is unlike the data's."""
        ...
