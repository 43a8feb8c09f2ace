"""Recording a trial: what it leaves behind once judged.

The distance driven (ground truth, summed step by step), the time lost, how often the robot was
lost and recovered, and, when asked, one record per step (pose, odometry, action, decision, the
recovery plan), the trajectory that ``scaleframe run --out`` writes and the visualizer replays.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch

from scaleframe.navigation.judge import Pose, Verdict
from scaleframe.navigation.navigator import Decision


@dataclass
class TrialResult:
    trial_id: str
    success: bool
    reason: str
    steps: int
    distance_m: float
    time_lost_s: float
    recoveries: int
    recoveries_succeeded: int
    final_distance_m: float | None
    records: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    replans: int = 0  # routes planned again after the first (off the route, recovered, an edge failed)
    failed_edges: list[tuple[int, int]] = field(default_factory=list)  # marked failed, in order
    collided_with: str | None = None  # what a collision hit, where the world says

    def summary(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "records"}


class TrialRecorder:
    """Counts and records a trial as it runs.

    A recovery is an episode of ``recover`` decisions; it succeeded when the next decision that is
    not a recovery says the robot was localized again. Without recovery a lost robot drives on
    from its best node, and those frames count as time lost too. ``locate`` maps a latent to its
    map node, for the records of recovery plans; ``record=False`` keeps the counts only.
    """

    def __init__(self, start_pose: Pose | None, locate: Callable[[torch.Tensor], int], record: bool = True) -> None:
        self.locate, self.record = locate, record
        self.distance_m = 0.0
        self.lost_steps = self.recoveries = self.recovered = 0
        self.last_pose = start_pose
        self.records: list[dict[str, Any]] = []
        self._was_lost = False
        self.replans = 0
        self.failed_edges: list[tuple[int, int]] = []

    def decided(self, decision: Decision) -> None:
        """Count one decision (before its action is driven)."""
        loc = decision.localization
        if decision.replanned not in (None, "start"):
            self.replans += 1
        if decision.failed_edge is not None:
            self.failed_edges.append(decision.failed_edge)
        if decision.mode == "recover":
            if not self._was_lost:
                self.recoveries += 1
            self._was_lost = True
            self.lost_steps += 1
            return
        if loc.lost:  # no recovery: lost, but carrying on from the best node
            self.lost_steps += 1
        if decision.recovered and self._was_lost:
            self.recovered += 1
        if not loc.lost:
            self._was_lost = False

    def stepped(self, t: int, decision: Decision, odom: Any, pose: Pose | None, info: dict[str, Any]) -> None:
        """Step ``t`` was driven with ``decision``'s action from odometry ``odom``; ``pose`` is where it
        ended (ground truth, None on a robot)."""
        if pose is not None and self.last_pose is not None:
            self.distance_m += math.dist(pose[:2], self.last_pose[:2])
        self.last_pose = pose
        if not self.record:
            return
        loc, plan = decision.localization, decision.recovery
        self.records.append({
            "t": t, "pose": pose, "odom": [float(v) for v in odom], "action": decision.action.tolist(),
            "mode": decision.mode, "node": loc.node, "value": loc.value, "lost": loc.lost,
            "waypoint": decision.waypoint, "value_to_goal": decision.value_to_goal,
            "route": list(decision.route[:20]), "phase": decision.phase, "replanned": decision.replanned,
            "failed_edge": None if decision.failed_edge is None else list(decision.failed_edge),
            "control": decision.control,
            "plan": None if plan is None else {
                "cost": plan.plan.cost, "terms": plan.cost_terms,
                "subgoal_nodes": [self.locate(z) for z in plan.subgoals]},
            "geodesic_to_goal": info.get("geodesic_to_goal")})

    def result(self, trial_id: str, verdict: Verdict, steps: int, goal: Pose | None, rate_hz: float,
               wall_s: float) -> TrialResult:
        """The trial's outcome; the final distance is the last pose's straight line to the goal."""
        final = None if self.last_pose is None or goal is None else math.dist(self.last_pose[:2], goal[:2])
        return TrialResult(trial_id, verdict.success, verdict.reason, steps, self.distance_m,
                           self.lost_steps / rate_hz, self.recoveries, self.recovered, final, self.records,
                           wall_s, self.replans, list(self.failed_edges), verdict.collided_with)
