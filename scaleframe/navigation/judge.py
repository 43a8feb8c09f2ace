"""Judging a trial: when it ends, and whether it succeeded.

A trial succeeds when the robot's ground-truth position comes within the world's goal radius of
the goal (``world.goal_radius``: the one radius, which the world's reward uses too). It ends
without success at the first intervention, checked in this order after every step: a collision,
no progress toward the goal for ``navigation.no_progress_s`` (the geodesic distance not 0.5 m
better than its best), leaving the world, and the time limit: ``navigation.max_steps`` or the
world's own (``truncated``; a trial sets it to its own with the reset option ``max_steps``),
whichever comes first. A navigator that says it has arrived ends the
trial before the step: with ground truth the radius would have judged an arrival, so it arrived
elsewhere; on a real robot its own word is all there is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

Pose = tuple[float, float, float]

#: the geodesic distance to the goal must improve by this much to count as progress (m)
PROGRESS_M = 0.5


@dataclass(frozen=True)
class Verdict:
    """How a trial ended: ``reason`` is one of :class:`scaleframe.events.TrialEnd`'s."""

    reason: str
    success: bool
    collided_with: str | None = None  # what a collision hit, where the world says (``info["collided_with"]``)


class TrialJudge:
    """Ends a trial (see the module doc). ``goal`` and ``goal_radius_m`` are None without ground
    truth (a real robot); ``no_progress_steps`` and ``max_steps`` are in control steps."""

    def __init__(self, goal: Pose | None, goal_radius_m: float | None, no_progress_steps: int,
                 max_steps: int) -> None:
        if goal is not None and goal_radius_m is None:
            raise ValueError("a trial with a goal pose needs the goal radius to judge it")
        self.goal, self.goal_radius_m = goal, goal_radius_m
        self.no_progress_steps, self.max_steps = no_progress_steps, max_steps
        self.best_geodesic, self.best_step = math.inf, 0

    def on_arrival(self) -> Verdict:
        """The navigator says it is at the goal (and stops)."""
        return Verdict("arrived_elsewhere", False) if self.goal is not None else Verdict("arrived", True)

    def after_step(self, t: int, pose: Pose | None, info: dict[str, Any], terminated: bool,
                   truncated: bool) -> Verdict | None:
        """The verdict once step ``t`` (from 0) has been driven, or None to drive on."""
        if info.get("collision"):
            hit = info.get("collided_with")
            return Verdict("collision", False, None if hit is None else str(hit))
        if self.goal is not None and pose is not None and self.goal_radius_m is not None \
                and math.dist(pose[:2], self.goal[:2]) <= self.goal_radius_m:
            return Verdict("goal", True)
        geodesic = info.get("geodesic_to_goal")
        if geodesic is not None:
            if geodesic < self.best_geodesic - PROGRESS_M:
                self.best_geodesic, self.best_step = geodesic, t
            elif t - self.best_step >= self.no_progress_steps:
                return Verdict("no_progress", False)
        if info.get("left_world"):
            return Verdict("left_world", False)
        if truncated or t + 1 >= self.max_steps:
            return Verdict("time_limit", False)
        if terminated:  # the world ended the episode for a reason of its own
            return Verdict("terminated", False)
        return None
