"""The deployment loop: localize, route, drive toward the next waypoint, recover when lost.

:class:`Navigator` decides one action per frame (Algorithm 2 around the topological map);
:func:`run_trial` drives a world with it, judges the trial (success within the radius of the goal
pose, or an intervention: collision, no progress, time limit) and tells observers through the
event hooks.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from scaleframe.errors import ConfigError
from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localization, Localizer, best_of
from scaleframe.navigation.recovery import Recovery, RecoveryStep
from scaleframe.navigation.routing import RouteField, route_field
from scaleframe.navigation.topological_map import TopologicalMap


@dataclass
class Decision:
    """What the navigator decided for one frame."""

    action: np.ndarray  # float32 [2]
    mode: str  # "navigate", "recover" or "arrived"
    localization: Localization
    waypoint: int | None
    route: tuple[int, ...]
    recovered: bool = False
    recovery: RecoveryStep | None = None
    value_to_goal: float = float("nan")


class Navigator:
    """Topological navigation with SCALE's localization recovery (or without, like ReViND/ViNG)."""

    def __init__(self, model: Any, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None) -> None:
        self.model, self.map, self.config, self.recovery = model, tmap, config, recovery
        self.localizer = Localizer(tmap, model, config)
        value_config = getattr(getattr(model, "value_function", None), "config", None)
        v_min = -(float(getattr(value_config, "d_max", 29)) + 1.0)  # V of a goal that is nowhere near
        self.tracker = BeliefTracker(self.localizer, v_min) if config.localization == "bayes" else None
        self.history: deque[torch.Tensor] = deque(maxlen=max(1, int(getattr(model, "history_len", 1))))
        self.last_node: int | None = None
        self.lost = False
        self.field: RouteField | None = None
        self.z_goal: torch.Tensor | None = None
        self.goal_node: int | None = None
        self.novelty_threshold = novelty_threshold(model, tmap, config)
        self.recent_novelty: deque[float] = deque(maxlen=config.lost_novelty_frames)

    def reset(self) -> None:
        self.history.clear()
        self.recent_novelty.clear()
        self.last_node, self.lost = None, False
        if self.tracker is not None:
            self.tracker.reset()
        if self.recovery is not None:
            self.recovery.reset()

    @torch.no_grad()
    def set_goal(self, goal_rgb: np.ndarray) -> Localization:
        """Localize the goal image on the map (globally) and route every node toward it."""
        self.z_goal = self.model.encode(goal_rgb[None])[0]
        loc = self.localizer.localize(self.z_goal, None)
        self.goal_node = loc.node
        self.field = route_field(self.map, loc.node)
        return loc

    def route_from(self, node: int, limit: int = 50) -> tuple[int, ...]:
        """The next ``limit`` nodes of the route from ``node`` (the whole route is never needed)."""
        return tuple(self.field.route(node, limit)) if self.field is not None else (node,)

    @torch.no_grad()
    def planned_route(self, rgb: np.ndarray, limit: int = 50) -> tuple[int, ...]:
        """The route from where ``rgb`` localizes (globally) to the goal node."""
        loc = self.localizer.localize(self.model.encode(rgb[None])[0], None)
        return self.route_from(loc.node, limit)

    @torch.no_grad()
    def routable_node(self, z_t: torch.Tensor, loc: Localization) -> int:
        """The node to route from: the localized one, or, when no route leads from it to the goal,
        the best node V still counts as here (V >= V_loc) among the window and the latent
        neighbours that has a route (one trajectory's nodes may lead nowhere near the goal while
        another trajectory's nodes of the same place do)."""
        assert self.field is not None
        if self.field.reachable(loc.node):
            return loc.node
        cand = np.union1d(self.localizer.window(loc.node), self.localizer.nearest(z_t, self.config.prefilter))
        cand = cand[np.isfinite(self.field.distance[cand])]
        if len(cand) == 0:
            return loc.node
        node, value = best_of(self.localizer.values(z_t, cand), cand)
        return node if value >= self.config.v_loc else loc.node

    @torch.no_grad()
    def decide(self, rgb: np.ndarray) -> Decision:
        assert self.field is not None and self.z_goal is not None, "call set_goal first"
        cfg = self.config
        z_t = self.model.encode(rgb[None])[0]
        loc = self.tracker.localize(z_t) if self.tracker is not None else self.localizer.localize(z_t, self.last_node)
        if self.novelty_threshold is not None:
            self.recent_novelty.append(float(self.model.novelty(z_t[None])[0]))
            novelty = sum(self.recent_novelty) / len(self.recent_novelty)
            loc = dataclasses.replace(loc, novelty=novelty, novelty_threshold=self.novelty_threshold)
            loc = dataclasses.replace(loc, lost=loc.lost or loc.novel)
        v_goal = float(self.model.value(z_t[None], self.z_goal[None])[0])

        if loc.lost and self.recovery is not None:
            self.lost = True
            past = list(self.history)[-(self.history.maxlen - 1):] if self.history.maxlen > 1 else []
            history = torch.stack([*past, z_t]) if past else z_t[None]
            if len(history) < self.history.maxlen:  # pad with the oldest latent, as in training
                history = torch.cat([history[:1].expand(self.history.maxlen - len(history), -1), history])
            step = self.recovery.step(z_t, history, self.z_goal)
            return Decision(step.action.numpy().astype(np.float32), "recover", loc, None, (), False, step, v_goal)

        recovered = self.lost and not loc.lost
        self.lost = loc.lost  # without recovery a lost robot takes its best node anyway
        self.last_node = loc.node
        self.history.append(z_t)
        route = self.route_from(self.routable_node(z_t, loc))
        if loc.node == self.goal_node and v_goal >= cfg.v_arrive:
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, route, recovered, None, v_goal)
        # the waypoint: the first node ahead on the route that V does not yet count as reached
        ahead = list(route[1:1 + cfg.lookahead]) or [route[-1]]
        targets = self.map.latents[torch.tensor(ahead)]
        reached = self.model.value(z_t[None].expand(len(ahead), -1), targets) >= cfg.v_reached
        pick = next((i for i, r in enumerate(reached.tolist()) if not r), len(ahead) - 1)
        waypoint = ahead[pick]
        goal_latent = self.z_goal if waypoint == self.goal_node else self.map.latents[waypoint]
        action = self.model.policy(z_t[None], goal_latent[None])[0]
        return Decision(action.numpy().astype(np.float32), "navigate", loc, waypoint, route, recovered, None,
                        v_goal)


@torch.no_grad()
def novelty_threshold(model: Any, tmap: TopologicalMap, config: NavigationConfig) -> float | None:
    """The novelty above which the robot counts as lost (``lost_novelty_quantile`` of the map
    nodes' own novelty), or None when the gate is off."""
    q = config.lost_novelty_quantile
    if q is None:
        return None
    if not callable(getattr(model, "novelty", None)):
        raise ConfigError("navigation.lost_novelty_quantile needs a bundle with a novelty estimator; "
                          "unset it or train the bundle with one")
    novelty = torch.cat([model.novelty(chunk) for chunk in tmap.latents.split(8192)]).double()
    return float(torch.quantile(novelty, q))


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

    def summary(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "records"}


def _pose(info: dict[str, Any]) -> tuple[float, float, float] | None:
    pose = info.get("pose")
    return None if pose is None else tuple(float(v) for v in pose)  # type: ignore[return-value]


def run_trial(world: Any, navigator: Navigator, hook: Any, reset_options: dict[str, Any], seed: int,
              trial_id: str = "run", method: str = "scale", world_name: str = "world",
              goal_rgb: np.ndarray | None = None, record: bool = True) -> TrialResult:
    """Drive one trial; observers hear every event through ``hook`` (a pluggy hook relay)."""
    cfg = navigator.config
    started = time.time()
    obs, info = world.reset(seed=seed, options=reset_options)
    goal_pose = getattr(world, "goal", None)
    if goal_rgb is None:
        if goal_pose is None:
            raise ValueError("a trial needs a goal pose or a goal image")
        goal_rgb = world.render_at(goal_pose)
    navigator.reset()
    navigator.set_goal(goal_rgb)
    start_pose = _pose(info)
    hook.scaleframe_trial_start(event=TrialStart(
        trial_id, method, world_name, start_pose, None if goal_pose is None else tuple(goal_pose), goal_rgb,
        {k: v for k, v in reset_options.items() if k not in ("start", "goal")}, world, navigator.map,
        navigator.planned_route(obs["rgb"], limit=100_000)))

    rate = float(getattr(world, "control_rate_hz", 5.0))
    no_progress_steps = int(math.ceil(cfg.no_progress_s * rate))
    best_geo, best_geo_step = math.inf, 0
    distance, lost_steps, recoveries, recovered_count = 0.0, 0, 0, 0
    was_lost = False
    records: list[dict[str, Any]] = []
    reason, success, t = "time_limit", False, 0
    prev_pose = start_pose
    try:
        for t in range(cfg.max_steps):
            decision = navigator.decide(obs["rgb"])
            loc = decision.localization
            if decision.mode == "recover":
                if not was_lost:
                    recoveries += 1
                was_lost = True
                lost_steps += 1
                hook.scaleframe_lost(event=LostEvent(trial_id, t, loc.node, loc.value, cfg.v_loc, loc.novelty,
                                                     loc.novelty_threshold))
                step = decision.recovery
                assert step is not None
                hook.scaleframe_plan_chosen(event=PlanChosenEvent(
                    trial_id, t, step.plan.codes.numpy(), step.subgoals.numpy(), step.plan.cost, step.cost_terms,
                    step.plan.candidate_codes.numpy(), step.plan.candidate_costs.numpy(),
                    None if step.candidate_subgoals is None else step.candidate_subgoals.numpy()))
            else:
                if loc.lost:  # no recovery: lost, but carrying on from the best node
                    lost_steps += 1
                    hook.scaleframe_lost(event=LostEvent(trial_id, t, loc.node, loc.value, cfg.v_loc, loc.novelty,
                                                     loc.novelty_threshold))
                if decision.recovered and was_lost:
                    recovered_count += 1
                if not loc.lost:
                    was_lost = False
                    hook.scaleframe_localized(event=LocalizedEvent(trial_id, t, loc.node, loc.value,
                                                                   decision.recovered))
            if decision.mode == "arrived":
                # with ground truth the radius judges; a real robot has only its own word for it
                reason, success = ("arrived_elsewhere", False) if goal_pose is not None else ("arrived", True)
                break
            rgb, odom = obs["rgb"], obs["odom"]
            obs, _, terminated, truncated, info = world.step(decision.action)
            pose = _pose(info)
            if pose is not None and prev_pose is not None:
                distance += math.dist(pose[:2], prev_pose[:2])
            prev_pose = pose
            if record:
                records.append({
                    "t": t, "pose": pose, "odom": [float(v) for v in odom], "action": decision.action.tolist(),
                    "mode": decision.mode, "node": loc.node, "value": loc.value, "lost": loc.lost,
                    "waypoint": decision.waypoint, "value_to_goal": decision.value_to_goal,
                    "route": list(decision.route[:20]),
                    "plan": None if decision.recovery is None else {
                        "cost": decision.recovery.plan.cost, "terms": decision.recovery.cost_terms,
                        "subgoal_nodes": [navigator.localizer.localize(z, None).node
                                          for z in decision.recovery.subgoals]},
                    "geodesic_to_goal": info.get("geodesic_to_goal")})
            hook.scaleframe_step(event=StepEvent(
                trial_id, t, t / rate, rgb, odom, decision.action, pose, None if loc.lost else loc.node,
                decision.mode, decision.route, {"value": loc.value, "geodesic_to_goal": info.get("geodesic_to_goal")}))
            if info.get("collision"):
                reason = "collision"
                break
            if goal_pose is not None and pose is not None and \
                    math.dist(pose[:2], goal_pose[:2]) <= cfg.success_radius_m:
                reason, success = "goal", True
                break
            geo = info.get("geodesic_to_goal")
            if geo is not None:
                if geo < best_geo - 0.5:
                    best_geo, best_geo_step = geo, t
                elif t - best_geo_step >= no_progress_steps:
                    reason = "no_progress"
                    break
            if info.get("left_world"):
                reason = "left_world"
                break
            if truncated or terminated:
                reason = "time_limit" if truncated else reason
                if terminated:
                    break
    except KeyboardInterrupt:
        reason = "stopped"
        raise
    finally:
        final = None if prev_pose is None or goal_pose is None else math.dist(prev_pose[:2], goal_pose[:2])
        result = TrialResult(trial_id, success, reason, t + 1, distance, lost_steps / rate, recoveries,
                             recovered_count, final, records, time.time() - started)
        hook.scaleframe_trial_end(event=TrialEnd(trial_id, success, reason, t + 1, distance,
                                                 result.summary()))
    return result
