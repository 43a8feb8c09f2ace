"""An observer that prints what happens during a trial, as it happens (used by ``scaleframe run``)."""

from __future__ import annotations

import sys
from typing import TextIO

from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.hookspecs import hookimpl


class ConsoleReporter:
    """Prints the start, every ``every`` steps, each loss and recovery, and the outcome."""

    def __init__(self, every: int = 10, stream: TextIO | None = None) -> None:
        self.every, self.stream = every, stream or sys.stdout
        self.lost_since: int | None = None
        self.route_len = 0

    def _say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    @hookimpl
    def scaleframe_trial_start(self, event: TrialStart) -> None:
        self.route_len = len(event.route)
        start = "unknown" if event.start_pose is None else "({:.1f}, {:.1f}, {:.2f})".format(*event.start_pose)
        goal = "image" if event.goal_pose is None else "({:.1f}, {:.1f}, {:.2f})".format(*event.goal_pose)
        self._say(f"[{event.trial_id}] {event.method} in {event.world}: start {start}, goal {goal}, "
                  f"goal node {event.route[-1] if event.route else '?'}")

    @hookimpl
    def scaleframe_lost(self, event: LostEvent) -> None:
        if self.lost_since is None:
            self.lost_since = event.t
            if event.best_value < event.threshold or event.novelty is None:
                self._say(f"  t={event.t:4d}  LOST: best node {event.best_node} has V = {event.best_value:.1f} "
                          f"< V_loc = {event.threshold:.0f}")
            else:
                self._say(f"  t={event.t:4d}  LOST: the frames look novel ({event.novelty:.1f} > "
                          f"{event.novelty_threshold:.1f}); best node {event.best_node}, V = {event.best_value:.1f}")

    @hookimpl
    def scaleframe_plan_chosen(self, event: PlanChosenEvent) -> None:
        if (event.t - (self.lost_since or 0)) % self.every == 0:
            terms = ", ".join(f"{k} {v:.2f}" for k, v in event.cost_terms.items() if v)
            self._say(f"  t={event.t:4d}  recovering: plan cost {event.cost:.2f} ({terms})")

    @hookimpl
    def scaleframe_localized(self, event: LocalizedEvent) -> None:
        if event.recovered or self.lost_since is not None:
            since = self.lost_since if self.lost_since is not None else event.t
            self._say(f"  t={event.t:4d}  RECOVERED: localized at node {event.node} (V = {event.value:.1f}) "
                      f"after {event.t - since} steps")
            self.lost_since = None

    @hookimpl
    def scaleframe_step(self, event: StepEvent) -> None:
        if event.t % self.every == 0:
            geo = event.info.get("geodesic_to_goal")
            to_go = f"{geo:6.1f} m to go" if geo is not None else f"{len(event.route):3d} nodes to go"
            where = f"node {event.node}" if event.node is not None else "lost"
            self._say(f"  t={event.t:4d}  {to_go}  {where:>10}  {event.mode}  "
                      f"v={event.action[0]:+.2f} w={event.action[1]:+.2f}")

    @hookimpl
    def scaleframe_trial_end(self, event: TrialEnd) -> None:
        outcome = "REACHED THE GOAL" if event.success else f"ended: {event.reason}"
        self._say(f"[{event.trial_id}] {outcome} after {event.steps} steps, {event.distance_m:.1f} m driven")
