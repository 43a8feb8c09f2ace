"""The deployment's decisions: localize, route, drive toward the next waypoint, recover when lost.

:class:`Navigator` decides one action per frame (Algorithm 2 around the topological map) from a
:class:`scaleframe.interfaces.DeployedModel`; :func:`scaleframe.navigation.trial.run_trial`
drives a world with it.

It commits to a route: planned once from where the robot is first localized, kept while the robot
is localized on or near it, and planned again only when the robot is localized off it for
``off_route_frames`` frames and, within ``KEEP_ROUTE_M`` (odometry) of where it was last on it,
only when the new route costs less than the committed one from where it was on it plus the
distance driven since (a robot turned toward an obstacle sees the place facing the other way, whose
own route may lead far round), after a recovery, or when a waypoint is not reached within
``waypoint_budget_s`` (that edge is then marked failed and left out for the rest of the trial).
Re-planning every frame instead makes a robot whose localization flickers between two nodes of one
place (on different trajectories, routed differently) turn left and right on the spot. After the
goal node, a final approach drives on the goal image until V says the goal is here.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from scaleframe.errors import ConfigError
from scaleframe.interfaces import ClearsCommands, ControlInput, Controller, DeployedModel, ModelsGround
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localization, Localizer, best_of
from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.pose_graph import wrap
from scaleframe.navigation.precomputed import Precomputed, check_rows, digest_state
from scaleframe.navigation.recovery import Recovery, RecoveryStep
from scaleframe.navigation.routing import RouteField, route_field
from scaleframe.navigation.topological_map import TopologicalMap

#: the goal image's place matches weighed: at most this many, within this much of the best similarity
GOAL_CANDIDATES = 8
GOAL_MARGIN = 0.05
#: planned again off the route within this distance (odometry) of where it was last on it, the robot
#: keeps its route when that costs no more by the map than the new one
KEEP_ROUTE_M = 3.0
#: on a map with node poses, the route node nearest the localized node's pose within this distance
#: (and ``navigation.route_near_rad``) is where the robot is on its route
ROUTE_NEAR_M = 2.0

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
    # why the route was planned again at this frame ("start", "off_route", "recovered",
    # "edge_failed"), and the edge (i, j) marked failed, if any
    replanned: str | None = None
    failed_edge: tuple[int, int] | None = None
    # "route", "final" on the final approach to the goal image, or "no_route": no route leads from
    # here to the goal node, and the robot stops there (it does not drive on the goal image from afar)
    phase: str = "route"
    control: dict[str, float] | None = None  # what the controller reports (e.g. its target's estimated pose)


class Navigator:
    """Topological navigation with SCALE's localization recovery (or without, like ReViND/ViNG)."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None, controller: Controller | None = None,
                 precomputed: Precomputed | None = None) -> None:
        """``precomputed``: where the node descriptors and the ground gate's scores made for this
        map and bundle are kept between runs (:mod:`scaleframe.navigation.precomputed`); None:
        computed here."""
        self.model, self.map, self.config, self.recovery = model, tmap, config, recovery
        self.precomputed = precomputed
        if controller is None:  # the value function's own policy, as the paper drives
            from scaleframe_plugins.controllers.policy import PolicyController

            controller = PolicyController()
        self.controller = controller
        self._place: PlaceIndex | None = None  # the map nodes' place descriptors, made once
        self._component: np.ndarray | None = None  # the map's connected parts (its pose graph's frames)
        self._frame_place: torch.Tensor | None = None  # this frame's place descriptor (place likelihood)
        self._frame_odom: np.ndarray | None = None  # this frame's odometry (the particle belief's motion)
        self.localizer = Localizer(tmap, model, config, self.place_index() if self.localizes_by_place else None)
        self.tracker = BeliefTracker(self.localizer)
        self.history: deque[torch.Tensor] = deque(maxlen=max(1, int(model.history_len)))
        self.last_node: int | None = None
        self.lost = False
        self.lost_run = 0  # frames lost in a row
        self.field: RouteField | None = None
        self.z_goal: torch.Tensor | None = None
        self.goal_node: int | None = None
        self.ground_threshold = ground_threshold(self.controller, tmap, config.lost_ground_quantile,
                                                 precomputed=precomputed)
        self.rate_hz = 5.0
        self._clear_route()

    def _clear_route(self) -> None:
        self.route: tuple[int, ...] | None = None  # the committed route, node ids to the goal node
        self.position = 0  # index in ``route`` of the node the robot is at
        self.failed: set[tuple[int, int]] = set()
        self.off_route = 0  # frames in a row localized off the route
        self.on_route_odom: np.ndarray | None = None  # odometry where the robot was last on the route
        self.odom: np.ndarray | None = None  # this frame's odometry, if the world gives it
        self.final = False  # on the final approach
        self.waypoint_since: tuple[int | None, int] = (None, 0)  # the waypoint and the frame it was set
        self.t = 0

    def reset(self, rate_hz: float | None = None) -> None:
        """Forget the last trial; ``rate_hz``: the world's control rate (for the waypoint budget)."""
        if rate_hz is not None:
            self.rate_hz = float(rate_hz)
        self._clear_route()
        self.history.clear()
        self.last_node, self.lost = None, False
        self.lost_run = 0  # frames lost in a row
        self.controller.reset()
        self.tracker.reset()
        if self.recovery is not None:
            self.recovery.reset()

    @torch.no_grad()
    def set_goal(self, goal_rgb: np.ndarray, goal_node: int | None = None) -> Localization:
        """Localize the goal image on the map (globally) and route every node toward it;
        ``goal_node`` overrides the goal's localization (a diagnostic that knows the goal's node)."""
        self.z_goal = self.model.encode(goal_rgb[None])[0]
        field = None
        if self.config.goal_lookup == "place" and goal_node is None:
            node, field = self._place_goal(goal_rgb)
            loc = Localization(node, float(self.localizer.values(self.z_goal, np.array([node]))[0]), False, "place")
        else:
            loc = self.localizer.localize(self.z_goal, None)
        if goal_node is not None:
            value = float(self.localizer.values(self.z_goal, np.array([goal_node]))[0])
            loc, field = Localization(int(goal_node), value, False, "given"), None
        self.goal_node = loc.node
        self.field = field if field is not None else route_field(self.map, loc.node)
        return loc

    def _place_goal(self, goal_rgb: np.ndarray) -> tuple[int, RouteField]:
        """The goal node by the place descriptor: of the best matches within ``GOAL_MARGIN`` of the
        best (at most ``GOAL_CANDIDATES``), the one the most nodes have a route to; and its routes."""
        nodes, sims = self.place_index().search(self.model.describe(goal_rgb[None])[0], GOAL_CANDIDATES)
        chosen, chosen_field, chosen_reach = -1, None, -1
        for sim, node in zip(sims.tolist(), nodes.tolist(), strict=True):
            if sim < sims[0].item() - GOAL_MARGIN:
                break
            field = route_field(self.map, int(node))
            reach = int(np.isfinite(field.distance).sum())
            if reach > chosen_reach:
                chosen, chosen_field, chosen_reach = int(node), field, reach
        assert chosen_field is not None  # the best match itself is always weighed
        return chosen, chosen_field

    @property
    def localizes_by_place(self) -> bool:
        """Whether the belief weighs the frames' place descriptors (``belief_likelihood = "place"``)."""
        return self.config.belief_likelihood == "place"

    def place_index(self) -> PlaceIndex:
        """The map nodes' place descriptors (the bundle's place recognizer on the node images),
        described on first use; ConfigError (one line) when the bundle or the map cannot give them."""
        if self._place is None:
            setting = "navigation.belief_likelihood = 'place'" if self.localizes_by_place else \
                "navigation.goal_lookup = 'place'"
            fallback = "navigation.belief_likelihood=value" if self.localizes_by_place else \
                "navigation.goal_lookup=value"
            if self.model.place is None:
                raise ConfigError(f"{setting} needs a bundle with a place recognizer; add one with `scaleframe "
                                  f"train --stage 5 --resume`, or set {fallback}")
            if self.map.rgb is None:
                raise ConfigError(f"{setting} needs a map with its node images; build the map again with "
                                  f"`scaleframe map`, or set {fallback}")
            cfg = self.config
            self._place = PlaceIndex(self._node_descriptors(), self.map.trajectory, cfg.exact_prefilter_below,
                                     cfg.prefilter_dims)
        return self._place

    def _node_descriptors(self) -> torch.Tensor:
        """The place descriptors of the map's node images: kept ones when ``precomputed`` holds
        them for this map and recognizer, else described now (and kept)."""
        rgb = self.map.rgb
        assert rgb is not None
        recognizer = digest_state(self.model.place)
        if self.precomputed is None or recognizer is None:
            return self.model.describe(rgb)
        kept = self.precomputed.array(
            f"place descriptors of the {len(rgb)} map nodes", "place-descriptors",
            {"images": self.precomputed.images_digest(rgb), "recognizer": recognizer},
            lambda: self.model.describe(rgb).numpy(), lambda rows: self.model.describe(rgb[rows]).numpy(),
            check_rows(len(rgb)))
        return torch.from_numpy(kept)

    def place_descriptors(self) -> torch.Tensor:
        """The map nodes' place descriptors ``[M, D]`` (see :meth:`place_index`)."""
        return self.place_index().descriptors

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        """Where frame latent ``z_t`` (place descriptor ``place``, for the place likelihood) is on
        the map (the belief's mode); a diagnostic that knows the robot's node overrides this."""
        return self.tracker.localize(z_t, place, self._frame_odom)

    def route_from(self, node: int, limit: int = 50) -> tuple[int, ...]:
        """The next ``limit`` nodes of the route from ``node`` (the whole route is never needed)."""
        return tuple(self.field.route(node, limit)) if self.field is not None else (node,)

    def notes(self) -> dict[str, Any]:
        """What a trial's row says of this navigator beyond the common columns (none here; a
        diagnostic navigator adds its own)."""
        return {}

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
        another trajectory's nodes of the same place do); with the place likelihood, the most
        similar such node among the window and the frame's best place matches, if its similarity
        is above the lost threshold."""
        assert self.field is not None
        if self.field.reachable(loc.node):
            return loc.node
        if self.localizes_by_place and self._frame_place is not None:
            # the place likelihood's word: the most similar node with a route that still counts as here
            index, threshold = self.place_index(), self.tracker.place_threshold
            cand = np.union1d(self.localizer.window(loc.node), index.search(self._frame_place,
                                                                            self.config.place_candidates)[0])
            cand = cand[np.isfinite(self.field.distance[cand])]
            if len(cand) == 0:
                return loc.node
            sims = index.similarities(self._frame_place, cand)
            best = int(torch.argmax(sims))
            return int(cand[best]) if threshold is None or float(sims[best]) >= threshold else loc.node
        cand = np.union1d(self.localizer.window(loc.node), self.localizer.nearest(z_t, self.config.prefilter))
        cand = cand[np.isfinite(self.field.distance[cand])]
        if len(cand) == 0:
            return loc.node
        node, value = best_of(self.localizer.values(z_t, cand), cand)
        return node if value >= self.config.v_loc else loc.node

    @torch.no_grad()
    def decide(self, rgb: np.ndarray, odom: np.ndarray | None = None) -> Decision:
        """One action for frame ``rgb`` (``odom``: the robot's wheel odometry (x, y, yaw), if any,
        which a controller may use to fuse its estimates over frames)."""
        assert self.field is not None and self.z_goal is not None, "call set_goal first"
        cfg = self.config
        z_t = self.model.encode(rgb[None])[0]
        self._frame_place = self.model.describe(rgb[None])[0] if self.localizes_by_place else None
        self._frame_odom = None if odom is None else np.asarray(odom, np.float64)
        odom_t = None if odom is None else tuple(float(v) for v in odom)  # as the controller takes it
        loc = self.localize(z_t, self._frame_place)
        own_lost = loc.lost  # what the localization itself says, before the gate
        if self.ground_threshold is not None:
            ground = float(self.controller.ground_novelty(rgb))  # type: ignore[attr-defined]
            loc = dataclasses.replace(loc, ground=ground, ground_threshold=self.ground_threshold)
            loc = dataclasses.replace(loc, lost=loc.lost or loc.off_ground)
        lost_by = ((loc.signal,) if own_lost else ()) + (("ground",) if loc.off_ground else ())
        loc = dataclasses.replace(loc, lost_by=lost_by)
        v_goal = float(self.model.value(z_t[None], self.z_goal[None])[0])

        self.lost_run = self.lost_run + 1 if loc.lost else 0
        if loc.lost and self.recovery is not None and self.lost_run >= cfg.recover_after_frames:
            self.lost = True
            past = list(self.history)[-(self.history.maxlen - 1):] if self.history.maxlen > 1 else []
            history = torch.stack([*past, z_t]) if past else z_t[None]
            if len(history) < self.history.maxlen:  # pad with the oldest latent, as in training
                history = torch.cat([history[:1].expand(self.history.maxlen - len(history), -1), history])
            step = self.recovery.step(z_t, history, self.z_goal)
            action = step.action.numpy().astype(np.float32)
            if isinstance(self.controller, ClearsCommands):  # the route's obstacle check, for recovery's command
                action = self.controller.cleared(rgb, odom_t, action)
            return Decision(action, "recover", loc, None, (), False, step, v_goal)

        recovered = self.lost and not loc.lost
        self.lost = loc.lost  # without recovery a lost robot takes its best node anyway
        self.last_node = loc.node
        self.history.append(z_t)
        t, self.t = self.t, self.t + 1
        self.odom = None if odom is None else np.asarray(odom, np.float64)
        replanned, failed = self._keep_or_replan(z_t, loc, recovered)
        assert self.route is not None
        route = self.route[self.position:]
        if (loc.node == self.goal_node or self.final) and v_goal >= cfg.v_arrive:
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, route, recovered, None, v_goal,
                            replanned, failed, "final" if self.final else "route")
        if not self.final and self.position >= len(self.route) - 1:
            if self.route[-1] != self.goal_node:  # no route leads to the goal: nothing to follow
                return Decision(np.zeros(2, np.float32), "arrived", loc, None, route, recovered, None, v_goal,
                                replanned, failed, "no_route")
            self.final = True  # at the goal node: drive on the goal image from here
        if self.final:
            ahead, ids, ahead_odom, ahead_traj, ahead_pose = self.z_goal[None], np.array([-1]), None, None, None
        else:
            ids = np.asarray(route[:max(2, self.controller.horizon)], np.int64)
            ahead = self.map.latents[torch.from_numpy(ids)]
            ahead_odom, ahead_traj = self.map.odom[ids], self.map.trajectory[ids]
            ahead_pose = None if self.map.metric_pose is None else self.map.metric_pose[ids]
        step = ControlInput(rgb, z_t, odom_t, ahead, ids,
                            ahead_odom, ahead_traj, self.z_goal, self.goal_node, self.final, self.model,
                            cfg.v_reached, cfg.lookahead, ahead_pose)
        out = self.controller.act(step)
        if out.at_goal:
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, route, recovered, None, v_goal,
                            replanned, failed, "final" if self.final else "route", out.info)
        if self.final:
            return Decision(np.asarray(out.action, np.float32), "navigate", loc, self.goal_node, route, recovered,
                            None, v_goal, replanned, failed, "final", out.info)
        waypoint = int(ids[min(max(out.target, 1 if len(ids) > 1 else 0), len(ids) - 1)])
        if self.waypoint_since[0] != waypoint:
            self.waypoint_since = (waypoint, t)
        return Decision(np.asarray(out.action, np.float32), "navigate", loc, waypoint, route, recovered, None,
                        v_goal, replanned, failed, "route", out.info)

    def _plan(self, z_t: torch.Tensor, loc: Localization, start: int | None = None) -> None:
        """Commit to the route from where the robot is (``start``, else a routable node of this
        place); a route that does not reach the goal node does not replace one that does (the robot
        keeps to the one it has, and plans again later)."""
        start = self.routable_node(z_t, loc) if start is None else start
        route = self.route_from(start, limit=100_000)
        if route[-1] != self.goal_node and self.route is not None and self.route[-1] == self.goal_node:
            self.off_route, self.on_route_odom = 0, self.odom
            return
        self.route = route
        self.position, self.off_route, self.final = 0, 0, False
        self.on_route_odom = self.odom
        self.waypoint_since = (None, self.t)

    def _strayed_m(self) -> float | None:
        """The odometry distance from where the robot was last on the route (None without odometry)."""
        if self.odom is None or self.on_route_odom is None:
            return None
        return float(np.hypot(*(self.odom[:2] - self.on_route_odom[:2])))

    def _committed_is_cheaper(self, start: int, strayed: float | None) -> bool:
        """Whether the robot, within ``KEEP_ROUTE_M`` (odometry) of where it was last on the committed
        route, does better to keep it: the committed route from the node it was last on, plus the
        distance ``strayed`` since, costs no more than the route from ``start``, where it is now."""
        assert self.field is not None and self.route is not None
        if strayed is None or self.route[-1] != self.goal_node:
            return False
        if strayed > KEEP_ROUTE_M:
            return False
        committed = float(self.field.distance[self.route[self.position]]) + strayed
        return committed <= float(self.field.distance[start])

    def _metrically_near(self, node: int, stretch: np.ndarray) -> np.ndarray:
        """The nodes of ``stretch`` within ``ROUTE_NEAR_M`` and ``route_near_rad`` of ``node`` by the
        map's pose-graph poses, nearest first (a turn counted at 0.5 m per rad)."""
        assert self.map.metric_pose is not None
        pose = self.map.metric_pose
        d, turn = _pose_gaps(pose[stretch], pose[node])
        ok = (d <= ROUTE_NEAR_M) & (turn <= self.config.route_near_rad)
        if self._component is None:
            from scipy.sparse.csgraph import connected_components

            self._component = connected_components(self.map.graph(), directed=False)[1]
        ok &= self._component[stretch] == self._component[node]
        order = np.argsort(d + 0.5 * turn)
        return stretch[order[ok[order]]]

    def _keep_or_replan(self, z_t: torch.Tensor, loc: Localization, recovered: bool
                        ) -> tuple[str | None, tuple[int, int] | None]:
        """Follow the committed route, or plan it again (and why); the edge marked failed, if any."""
        cfg = self.config
        if self.route is None:
            self._plan(z_t, loc)
            return "start", None
        if recovered:
            self._plan(z_t, loc)
            return "recovered", None
        # where on the route the robot is: its node, or the route node V prefers among those near it
        lo, hi = max(0, self.position - 2), min(len(self.route), self.position + cfg.lookahead + cfg.window + 1)
        stretch = np.asarray(self.route[lo:hi])
        metric = self.map.metric_pose is not None
        if loc.node in self.route[lo:hi]:
            self.position, self.off_route = lo + self.route[lo:hi].index(loc.node), 0
            self.on_route_odom = self.odom
        elif metric and len(nearest := self._metrically_near(loc.node, stretch)):
            self.position, self.off_route = lo + self.route[lo:hi].index(int(nearest[0])), 0
            self.on_route_odom = self.odom
        else:
            near = stretch[np.isin(stretch, self.localizer.window(loc.node))] if not metric else stretch[:0]
            if not len(near) and self.localizes_by_place and self._frame_place is not None \
                    and loc.place_similarity is not None:
                # the place likelihood's word: a route node about as similar as the best match is
                # this place too (the belief's mode may sit on another trajectory's node of it)
                sims = self.place_index().similarities(self._frame_place, stretch)
                if float(sims.max()) >= loc.place_similarity - cfg.route_place_margin:
                    near = stretch[int(torch.argmax(sims)):][:1]
            if len(near):
                node, _ = best_of(self.localizer.values(z_t, near), near)
                self.position, self.off_route = lo + self.route[lo:hi].index(node), 0
                self.on_route_odom = self.odom
            else:
                self.off_route += 1
                if self.off_route >= cfg.off_route_frames:
                    start = self.routable_node(z_t, loc)
                    if self._committed_is_cheaper(start, self._strayed_m()):
                        self.off_route = 0  # and it counts off the route afresh from here
                        return None, None
                    self._plan(z_t, loc, start)
                    return "off_route", None
        # a waypoint not reached within the budget: the edge toward it cannot be driven
        waypoint, since = self.waypoint_since
        if waypoint is not None and not self.final and self.t - since > cfg.waypoint_budget_s * self.rate_hz \
                and self.position < len(self.route) - 1:
            edge = (int(self.route[self.position]), int(self.route[self.position + 1]))
            self.failed.add(edge)
            assert self.goal_node is not None
            self.field = route_field(self.map, self.goal_node, self.failed)
            self._plan(z_t, loc)
            return "edge_failed", edge
        return None, None


def _pose_gaps(poses: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[N, 3]`` poses against one ``pose``: their distances (m) and their turns (rad, absolute)."""
    return np.hypot(*(poses[:, :2] - pose[:2]).T), np.abs(wrap(poses[:, 2] - pose[2]))


def ground_threshold(controller: Any, tmap: TopologicalMap, q: float | None, sample: int = 2000,
                     seed: int = 0, precomputed: Precomputed | None = None) -> float | None:
    """The ground novelty above which the robot counts as lost: the ``q`` quantile
    (``navigation.lost_ground_quantile``) of the controller's ``ground_novelty`` on ``sample`` of the
    map's node images, or None when ``q`` is None (the gate is off); ConfigError (one line) when
    the controller or the map cannot give it. ``precomputed``: where the sample's scores are kept
    between runs."""
    if q is None:
        return None
    if not isinstance(controller, ModelsGround):
        raise ConfigError(f"navigation.lost_ground_quantile needs a controller that models the ground the data "
                          f"drove on (ground_novelty), and {type(controller).__name__} does not; use the pose "
                          "controller (--controller pose), or set navigation.lost_ground_quantile=off")
    if tmap.rgb is None or len(tmap.rgb) == 0:
        raise ConfigError("navigation.lost_ground_quantile needs a map with its node images; build the map again "
                          "with `scaleframe map`, or set navigation.lost_ground_quantile=off")
    rng = np.random.default_rng([seed, 10])
    pick = np.sort(rng.choice(len(tmap.rgb), size=min(sample, len(tmap.rgb)), replace=False))
    rgb = tmap.rgb

    def scores(rows: np.ndarray) -> np.ndarray:
        return np.array([controller.ground_novelty(rgb[i]) for i in pick[rows]], np.float64)

    everything = np.arange(len(pick))
    state = digest_state(controller)
    if precomputed is None or state is None:
        return float(np.quantile(scores(everything), q))
    kept = precomputed.array(f"ground novelty of {len(pick)} map node images", "ground-novelty",
                             {"images": precomputed.images_digest(rgb), "controller": state, "picks": len(pick),
                              "seed": seed}, lambda: scores(everything), scores, check_rows(len(pick)))
    return float(np.quantile(kept, q))
