"""An observer that prints what happens during a trial, as it happens (used by ``scaleframe run``)."""

from __future__ import annotations

import sys
from typing import TextIO

from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.hookspecs import hookimpl


class ConsoleReporter:
    """Prints the start, every ``every`` steps, each loss and recovery, and the outcome.

    Times are control steps with their seconds beside them (``step  40 (8.0 s)``, at ``rate_hz``);
    ``recovery=False`` (``--no-recovery``) reports a return to the map as "localized again", since
    nothing recovered the robot."""

    def __init__(self, every: int = 10, stream: TextIO | None = None, rate_hz: float = 5.0,
                 recovery: bool = True) -> None:
        self.every, self.stream = every, stream or sys.stdout
        self.rate_hz, self.recovery = rate_hz, recovery
        self.lost_since: int | None = None
        self.route_len = 0
        self.final = False

    def _say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def _when(self, t: int) -> str:
        return f"step {t:4d} ({t / self.rate_hz:5.1f} s)"

    def _span(self, steps: int) -> str:
        return f"{steps} steps ({steps / self.rate_hz:.1f} s)"

    @hookimpl
    def scaleframe_trial_start(self, event: TrialStart) -> None:
        self.route_len, self.final, self.lost_since = len(event.route), False, None
        start = "unknown" if event.start_pose is None else "({:.1f}, {:.1f}, {:.2f})".format(*event.start_pose)
        goal = "image" if event.goal_pose is None else "({:.1f}, {:.1f}, {:.2f})".format(*event.goal_pose)
        self._say(f"[{event.trial_id}] {event.method} in {event.world}: start {start}, goal {goal}, "
                  f"goal node {event.route[-1] if event.route else '?'}")

    @hookimpl
    def scaleframe_lost(self, event: LostEvent) -> None:
        if self.lost_since is None:
            self.lost_since = event.t
            self._say(f"  {self._when(event.t)}  LOST: {lost_reasons(event)}")

    @hookimpl
    def scaleframe_plan_chosen(self, event: PlanChosenEvent) -> None:
        if (event.t - (self.lost_since or 0)) % self.every == 0:
            terms = ", ".join(f"{k} {v:.2f}" for k, v in event.cost_terms.items() if v)
            self._say(f"  {self._when(event.t)}  recovering: plan cost {event.cost:.2f} ({terms})")

    @hookimpl
    def scaleframe_localized(self, event: LocalizedEvent) -> None:
        if event.recovered or self.lost_since is not None:
            since = self.lost_since if self.lost_since is not None else event.t
            what = "RECOVERED: localized" if self.recovery else "localized again"
            self._say(f"  {self._when(event.t)}  {what} at node {event.node}: {localized_reasons(event)}, "
                      f"after {self._span(event.t - since)} lost")
            self.lost_since = None

    @hookimpl
    def scaleframe_step(self, event: StepEvent) -> None:
        why, edge = event.info.get("replanned"), event.info.get("failed_edge")
        if edge is not None:
            self._say(f"  {self._when(event.t)}  EDGE FAILED: {edge[0]} -> {edge[1]} not driven within the "
                      f"waypoint budget; left out of routes from now on")
        if why not in (None, "start"):
            reasons = {"off_route": "localized off the route", "recovered": "after the recovery",
                       "edge_failed": "around the failed edge"}
            self._say(f"  {self._when(event.t)}  RE-PLANNED ({reasons.get(why, why)}): {len(event.route)} nodes "
                      f"to the goal node")
        if event.info.get("phase") == "final" and not self.final:
            self.final = True
            self._say(f"  {self._when(event.t)}  at the goal node: final approach on the goal image")
        if event.t % self.every == 0:
            geo = event.info.get("geodesic_to_goal")
            to_go = f"{geo:6.1f} m to go" if geo is not None else f"{len(event.route):3d} nodes to go"
            where = f"node {event.node}" if event.node is not None else "lost"
            self._say(f"  {self._when(event.t)}  {to_go}  {where:>10}  {event.mode}  "
                      f"v={event.action[0]:+.2f} w={event.action[1]:+.2f}")

    @hookimpl
    def scaleframe_trial_end(self, event: TrialEnd) -> None:
        outcome = "REACHED THE GOAL" if event.success else f"ended: {event.reason}"
        replans = event.metrics.get("replans")
        tail = "" if not replans else f"; route planned again {replans} time(s)"
        self._say(f"[{event.trial_id}] {outcome} after {self._span(event.steps)}, "
                  f"{event.distance_m:.1f} m driven{tail}")


def lost_reasons(event: LostEvent) -> str:
    """What found the robot lost, in words: each signal of ``event.lost_by`` with its value and
    threshold, then the best node (an event without ``lost_by`` is read by its values)."""
    by = event.lost_by or (("ground",) if event.ground is not None and event.ground_threshold is not None else
                           ("value",) if event.best_value < event.threshold or event.novelty is None else ("novelty",))
    said = []
    for signal in by:
        if signal == "place" and event.place is not None and event.place_threshold is not None:
            said.append(f"the place match {event.place:.3f} < {event.place_threshold:.3f} (below what the map's "
                        f"own frames reach)")
        elif signal == "novelty" and event.novelty is not None and event.novelty_threshold is not None:
            said.append(f"the frames look novel ({event.novelty:.1f} > {event.novelty_threshold:.1f})")
        elif signal == "ground" and event.ground is not None and event.ground_threshold is not None:
            said.append(f"the ground ahead is unlike the ground the data drove on ({event.ground:.2f} > "
                        f"{event.ground_threshold:.2f})")
        elif signal == "value":
            said.append(f"V = {event.best_value:.1f} < V_loc = {event.threshold:.0f}")
    return "; ".join(said or ["localization failed"]) + f"; best node {event.best_node}"


def localized_reasons(event: LocalizedEvent) -> str:
    """What says the robot is localized, in words: the signal the localization is decided by,
    and each gate that is on, with their thresholds."""
    if event.by == "place" and event.place is not None and event.place_threshold is not None:
        said = [f"the place match {event.place:.3f} >= {event.place_threshold:.3f}"]
    elif event.by == "truth":
        said = ["by the simulator's true pose (a diagnostic)"]
    elif event.v_loc is not None:
        said = [f"V = {event.value:.1f} >= V_loc = {event.v_loc:.0f}"]
    else:
        said = [f"V = {event.value:.1f}"]
    if event.novelty is not None and event.novelty_threshold is not None:
        said.append(f"novelty {event.novelty:.1f} <= {event.novelty_threshold:.1f}")
    if event.ground is not None and event.ground_threshold is not None:
        said.append(f"ground {event.ground:.2f} <= {event.ground_threshold:.2f}")
    return ", ".join(said)
