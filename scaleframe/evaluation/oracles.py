"""Diagnostic navigators: a method with one part replaced by the simulator's ground truth.

An evaluation may read a simulated world's ground truth (:class:`scaleframe.interfaces.EvaluationWorld`);
these navigators do, and nothing else in scaleframe that drives does. Each is a
:class:`scaleframe.navigation.navigator.Navigator` on a method's bundle and map, so ``run_trial``,
the recorder, the judge and the events treat it as any other:

- ``goal`` (:class:`OracleGoalNavigator`): the goal node is the map node nearest the goal pose
  (``set_goal(goal_rgb, goal_node=...)``); localization and control are the method's own.
- ``localize`` (:class:`OracleLocalizeNavigator`): that, and every frame's node is the node nearest
  the robot's pose (``localize`` returns ``Localization(node, V(z_t, z_node), lost=False,
  searched="truth")``); the method's controller drives. Never lost, so it never recovers.
- ``pose`` (:class:`OraclePoseNavigator`): that, and the controller drives on the true relative
  poses of its targets (``use_pose_source``, see :class:`scaleframe.interfaces.Controller`)
  instead of its own estimates.
- ``drive`` (:class:`OracleDriveNavigator`): true start and goal nodes, the route planned once on
  the map's graph with the map's own costs, and a geometric driver (pure pursuit) that follows the
  true positions of the route's nodes in order. Between consecutive nodes it plans on the
  episode's free cells (``world.occupancy``: novel obstacles included) within ``corridor_m`` of the
  straight segment joining them, ``margin_m`` clear of what is blocked where it can; an edge that
  joins two places with no such path (a "wormhole": places far apart that looked alike) is driven
  straight, and fails as the map would make a robot fail. The first leg (from an off-path start)
  is planned the same way; the drive ends at the goal node, the last place the map gives (it does
  not drive on to the goal pose, which only ground truth knows). Where the
  world declares its moving things (ground truth ``"movers"``: the shuttle bus and pedestrians
  on their known paths), it gives way to them as a careful driver would (:class:`GiveWay`): what
  it measures is the map, not the bus's timetable.

A true node is the nearest map node by ground truth (``gt_pose``), preferring one facing the
pose's way (:class:`NodeTruth`); a map without ``gt_pose`` cannot serve an oracle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
import torch
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from scaleframe.errors import ConfigError
from scaleframe.evaluation.config import DIAGNOSTICS, DiagnosticMethodConfig
from scaleframe.interfaces import (
    Controller,
    DeployedModel,
    EvaluationWorld,
    MovingThings,
    PathNetwork,
    SimulatedWorldSettings,
    TakesPoseSource,
)
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import Localization
from scaleframe.navigation.navigator import Decision, Navigator
from scaleframe.navigation.pose_graph import compose, in_first_frame, inverse, wrap
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.routing import RouteField, route_field
from scaleframe.navigation.topological_map import FAR_M, TopologicalMap, route_hops, truth_graph

Pose = tuple[float, float, float]
#: penalty (times the distance) of a free cell within the margin of something blocked
MARGIN_COST = 6.0
#: a blocked leg end (a node under a novel obstacle) moves to the nearest free cell this near (m)
SNAP_M = 1.5
#: the driver counts a leg's end as reached this near (m)
REACHED_M = 0.3


# -- which methods are diagnostics, and the worlds and maps they need ---------------------------------------


def diagnostic_settings(config: Any) -> DiagnosticMethodConfig | None:
    """The method's settings when the resolved ``config``'s method is a diagnostic, else None."""
    if "method" not in config:
        return None
    settings = config["method"].config
    return settings if isinstance(settings, DiagnosticMethodConfig) else None


def diagnostic_of_method(pm: Any, name: str) -> str | None:
    """``"drive"``, ``"localize"`` or ``"goal"`` when the registered method ``name`` is a diagnostic."""
    cls = pm.get("method", name).component.config
    if isinstance(cls, type) and issubclass(cls, DiagnosticMethodConfig):
        return str(cls.model_fields["diagnostic"].default)
    return None


def check_world_settings(method: str, diagnostic: str, world_name: str, settings: Any) -> None:
    """Refuse, before the world is built, a world that is not simulated (the real robot)."""
    if not isinstance(settings, SimulatedWorldSettings):
        raise ConfigError(f"method {method!r} is a diagnostic ({DIAGNOSTICS[diagnostic][0]}) that reads the "
                          f"simulator's ground truth, and world {world_name!r} is not simulated; use it in a "
                          "simulated world (e.g. --world garden), or pick a method that reads no ground truth")


def ground_truth_world(world: Any, world_name: str, method: str, diagnostic: str) -> EvaluationWorld:
    """``world`` when it is an evaluation world that declares the ground truth ``diagnostic`` reads."""
    if not isinstance(world, EvaluationWorld):
        raise ConfigError(f"method {method!r} reads the simulator's ground truth, and world {world_name!r} is not "
                          "an evaluation world (scaleframe.interfaces.EvaluationWorld); use a simulated world")
    needs = DIAGNOSTICS[diagnostic][1]
    declared = frozenset(world.ground_truth)
    missing = sorted(needs - declared)
    if missing:
        raise ConfigError(f"method {method!r} reads the ground truth {', '.join(missing)}, which world {world_name!r} "
                          f"does not declare (its ground_truth: {', '.join(sorted(declared)) or 'nothing'}); add it "
                          "to the world or pick another method")
    return world


def check_map(tmap: TopologicalMap, method: str, map_name: str) -> np.ndarray:
    """The map's ground-truth node poses ``float [M, 3]``; a ConfigError for a map without them."""
    if tmap.gt_pose is None or len(tmap.gt_pose) != tmap.num_nodes:
        raise ConfigError(f"method {method!r} needs the map's ground-truth node poses, and map {map_name} has none "
                          "(gt_pose); build it with `scaleframe map` from a dataset collected in simulation")
    return np.asarray(tmap.gt_pose, np.float64)


# -- true nodes -------------------------------------------------------------------------------------------


class NodeTruth:
    """Map nodes by ground truth: the node nearest a pose, preferring one facing its way.

    A node whose heading differs from the pose's by more than ``heading_tolerance_rad`` counts
    ``heading_slack_m`` farther than it is: a node facing the pose's way wins unless one facing
    elsewhere is more than the slack nearer.
    """

    def __init__(self, gt_pose: np.ndarray, heading_tolerance_rad: float, heading_slack_m: float) -> None:
        self.xy = np.ascontiguousarray(gt_pose[:, :2], np.float64)
        self.yaw = np.asarray(gt_pose[:, 2], np.float64)
        self.tolerance, self.slack = heading_tolerance_rad, heading_slack_m

    def costs(self, pose: Any) -> np.ndarray:
        p = np.asarray(pose, np.float64)
        dist = np.hypot(self.xy[:, 0] - p[0], self.xy[:, 1] - p[1])
        if len(p) < 3:
            return dist
        off = np.abs(wrap(self.yaw - p[2])) > self.tolerance
        return dist + self.slack * off

    def nearest(self, pose: Any) -> int:
        return int(np.argmin(self.costs(pose)))

    def distance(self, node: int, xy: Any) -> float:
        return float(math.dist(self.xy[node], (float(xy[0]), float(xy[1]))))

    def start_node(self, pose: Any, reachable: np.ndarray) -> int:
        """The true node (:meth:`nearest`) when the route reaches the goal from it (``reachable
        [M]`` bool); else the best by the same rule among the nodes from which it does that lie at
        most ``heading_slack_m`` farther than the nearest node; else the true node."""
        cost = self.costs(pose)
        best = int(np.argmin(cost))
        if reachable[best]:
            return best
        dist = np.hypot(self.xy[:, 0] - float(pose[0]), self.xy[:, 1] - float(pose[1]))
        near = np.flatnonzero((dist <= dist.min() + self.slack) & reachable)
        return int(near[np.argmin(cost[near])]) if len(near) else best

    def goal_node(self, goal: Any, start_pose: Any, tmap: TopologicalMap, radius_m: float = 1.0,
                  most: int = 16) -> tuple[int, RouteField]:
        """The true goal node and every node's route to it: the :meth:`nearest` node when a route
        reaches it from the start node (:meth:`start_node`); else the nearest of the nodes facing the
        goal's way within ``radius_m`` of it (the map has one per trajectory that drove there; at most
        ``most``) that a route reaches; else the nearest node."""
        cost = self.costs(goal)
        dist = np.hypot(self.xy[:, 0] - float(goal[0]), self.xy[:, 1] - float(goal[1]))
        order = np.argsort(cost)
        near = [int(g) for g in order[:most] if dist[g] <= radius_m and cost[g] <= dist[g] + 1e-9]
        first = None
        for g in [int(order[0]), *near]:
            field = route_field(tmap, g)
            first = first or (g, field)
            if field.reachable(self.start_node(start_pose, np.isfinite(field.distance))):
                return g, field
        assert first is not None
        return first


# -- the oracles that keep the method's controller -----------------------------------------------------


class OracleGoalNavigator(Navigator):
    """The method's navigator with the true goal node (``set_goal``'s ``goal_node``)."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None, world: EvaluationWorld, settings: DiagnosticMethodConfig,
                 gt_pose: np.ndarray, controller: Controller | None = None) -> None:
        super().__init__(model, tmap, config, recovery, controller)
        self.world, self.settings = world, settings
        self.truth = NodeTruth(gt_pose, settings.heading_tolerance_rad, settings.heading_slack_m)

    def true_goal(self) -> Pose:
        """The episode's goal pose; a ConfigError when the trial gave the goal as an image only."""
        goal = self.world.goal
        if goal is None:
            raise ConfigError("a diagnostic (oracle) method needs the goal as a pose to find its true node; give "
                              "--goal x,y,yaw or --difficulty instead of --goal-image")
        return goal

    def true_goal_node(self) -> int:
        return self.truth.goal_node(self.true_goal(), self.world.pose(), self.map)[0]

    def set_goal(self, goal_rgb: np.ndarray, goal_node: int | None = None) -> Localization:
        return super().set_goal(goal_rgb, goal_node=self.true_goal_node() if goal_node is None else goal_node)


def never_lost(config: NavigationConfig) -> NavigationConfig:
    """``config`` without the gate that finds a robot lost by how its frames look (the ground
    ahead): a navigator on the simulator's localization knows where it is."""
    return config.model_copy(update={"lost_ground_quantile": None})


class OracleLocalizeNavigator(OracleGoalNavigator):
    """The method's controller on true localization and the true goal node: never lost."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None, world: EvaluationWorld, settings: DiagnosticMethodConfig,
                 gt_pose: np.ndarray, controller: Controller | None = None) -> None:
        super().__init__(model, tmap, never_lost(config), recovery, world, settings, gt_pose, controller)

    @torch.no_grad()
    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        node = self.truth.nearest(self.world.pose())
        value = float(self.localizer.values(z_t, np.array([node]))[0])
        return Localization(node, value, False, "truth")

    @torch.no_grad()
    def routable_node(self, z_t: torch.Tensor, loc: Localization) -> int:
        """The method's choice (the true node, or a node V counts as here that has a route); where
        neither has a route, the nearest node by the truth that has one, as oracle-drive's start is
        chosen (so that a trial oracle-drive can route is not stopped for want of a route)."""
        node = super().routable_node(z_t, loc)
        assert self.field is not None
        if self.field.reachable(node):
            return node
        return self.truth.start_node(self.world.pose(), np.isfinite(self.field.distance))

    def planned_route(self, rgb: np.ndarray, limit: int = 50) -> tuple[int, ...]:
        assert self.goal_node is not None, "call set_goal first"
        start = self.truth.nearest(self.world.pose())
        return tuple(route_field(self.map, self.goal_node).route(start, limit))


@runtime_checkable
class PosesSetting(Protocol):
    """A diagnostic's settings that say where the route's nodes are (``oracle-pose``'s ``poses``:
    "truth" or "map"); settings without it mean "truth"."""

    poses: str


class OraclePoseNavigator(OracleLocalizeNavigator):
    """oracle-localize, and the controller drives on the true relative poses of its targets (the
    route nodes by ``gt_pose``, the goal image at the episode's goal): what is left of its misses
    is its driving (pursuit, turning, the obstacle check), not its estimates.

    With ``poses = "map"`` (``oracle-pose-map``) the route nodes are where the map's pose graph
    (``metric_pose``) puts them, seen from the robot's true pose registered at the node it is at
    (the route's first node): the truth of the robot's pose among the nodes, the map's own poses
    for the nodes. What it loses against ``truth`` is the pose graph's. Nodes past the first hop
    of another frame of the pose graph (:func:`~scaleframe.navigation.pose_graph.in_first_frame`)
    and the goal image stay true."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None, world: EvaluationWorld, settings: DiagnosticMethodConfig,
                 gt_pose: np.ndarray, controller: Controller | None = None) -> None:
        super().__init__(model, tmap, config, recovery, world, settings, gt_pose, controller)
        if not isinstance(self.controller, TakesPoseSource):
            raise ConfigError(f"oracle-pose needs a controller that estimates where its targets are (the pose "
                              f"controller); {type(self.controller).__name__} does not: use oracle-localize")
        self.poses = str(settings.poses) if isinstance(settings, PosesSetting) else "truth"
        if self.poses == "map" and tmap.metric_pose is None:
            raise ConfigError("oracle-pose-map needs a map with a pose graph (metric_pose); build it again with "
                              "`scaleframe map`, or use oracle-pose")
        self._gt = np.asarray(gt_pose, np.float64)
        self.controller.use_pose_source(self.map_relative_poses if self.poses == "map" else self.true_relative_poses)

    def true_relative_poses(self, ids: Any) -> np.ndarray:
        """``[K, 3]``: map nodes ``ids`` (-1: the goal) in the robot's frame, by ground truth."""
        goal = np.asarray(self.true_goal(), np.float64)
        poses = np.stack([goal if int(i) == -1 else self._gt[int(i)] for i in ids])
        return compose(inverse(np.asarray(self.world.pose(), np.float64)), poses)

    def map_relative_poses(self, ids: Any) -> np.ndarray:
        """``[K, 3]``: map nodes ``ids`` in the robot's frame where the pose graph puts them, seen
        from the true pose registered at the first of them; past a frame jump and the goal (-1)
        by ground truth."""
        out = self.true_relative_poses(ids)
        nodes = [int(i) for i in ids if int(i) != -1]
        if not nodes:
            return out
        assert self.map.metric_pose is not None
        graph = np.asarray(self.map.metric_pose, np.float64)[nodes]
        robot = compose(compose(graph[0], inverse(self._gt[nodes[0]])), np.asarray(self.world.pose(), np.float64))
        same = in_first_frame(graph)
        out[:same] = compose(inverse(robot), graph[:same])  # the nodes come first in ids, the goal last
        return out


# -- the geometric driver ----------------------------------------------------------------------------------


class CorridorPlanner:
    """Paths on a world's occupancy grid, each restricted to a corridor around a straight segment.

    Cells are the grid's free cells (where the robot's centre fits); a free cell within
    ``margin_m`` of a blocked one costs :data:`MARGIN_COST` times its length, so a path keeps
    the margin where there is room and squeezes through where there is not.
    """

    def __init__(self, grid: PathNetwork, corridor_m: float, margin_m: float) -> None:
        free = np.asarray(grid.free, bool)
        c0 = grid.to_world(np.array([0]), np.array([0]))[0]
        c1 = grid.to_world(np.array([1]), np.array([1]))[0]
        self.centre0, self.res = np.asarray(c0, np.float64), float(c1[0] - c0[0])
        self.free, self.shape = free, free.shape
        clearance = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, 5) * self.res
        self.cost = np.where(free, np.where(clearance > margin_m, 1.0, MARGIN_COST), np.inf)
        self.corridor_m = corridor_m

    def blocked(self, xy: Any) -> bool:
        """Whether the robot's centre cannot be at ``xy`` (its cell is not free, or off the grid)."""
        r, c = self.cell(xy)
        return not (0 <= r < self.shape[0] and 0 <= c < self.shape[1] and self.free[r, c])

    def cell(self, xy: Any) -> tuple[int, int]:
        col = int(round((float(xy[0]) - self.centre0[0]) / self.res))
        row = int(round((float(xy[1]) - self.centre0[1]) / self.res))
        return row, col

    def centre(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.stack([self.centre0[0] + np.asarray(cols) * self.res, self.centre0[1] + np.asarray(rows) * self.res],
                        -1)

    def leg(self, a: np.ndarray, b: np.ndarray, corridor_m: float | None = None) -> np.ndarray | None:
        """Waypoints ``[N, 2]`` from ``a`` to ``b`` (or to the free cell nearest ``b`` where ``b``
        is blocked) on free cells within the corridor of the segment ab (``corridor_m``, default
        the planner's); None when there is no such path (the caller drives the segment straight)."""
        a, b = np.asarray(a, np.float64)[:2], np.asarray(b, np.float64)[:2]
        if math.dist(a, b) < self.res:
            return np.stack([a, b])
        corridor = self.corridor_m if corridor_m is None else corridor_m
        pad = corridor + self.res
        lo = np.minimum(a, b) - pad
        hi = np.maximum(a, b) + pad
        r0, c0 = self.cell(lo)
        r1, c1 = self.cell(hi)
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, self.shape[0] - 1), min(c1, self.shape[1] - 1)
        if r0 > r1 or c0 > c1:
            return None
        rows, cols = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        xy = self.centre(rows, cols)
        cost = self.cost[r0:r1 + 1, c0:c1 + 1].copy()
        cost[_segment_distance(xy, a, b) > corridor] = np.inf
        start, end = _snap(cost, xy, a), _snap(cost, xy, b)
        if start is None or end is None:
            return None
        width = cost.shape[1]
        graph = _cell_graph(cost, self.res)
        dist, pred = dijkstra(graph, directed=False, indices=start[0] * width + start[1], return_predecessors=True)
        target = end[0] * width + end[1]
        if not np.isfinite(dist[target]):
            return None
        chain = [target]
        while chain[-1] != start[0] * width + start[1]:
            chain.append(int(pred[chain[-1]]))
        rr, cc = np.unravel_index(np.array(chain[::-1]), cost.shape)
        points = xy[rr, cc]
        tail = b if end[2] else points[-1]  # b itself where its cell is free, else the cell it snapped to
        return np.vstack([a, points[1:-1], tail]) if len(points) > 2 else np.stack([a, tail])


def _segment_distance(xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point ``xy [..., 2]`` to the segment ab."""
    ab = b - a
    t = np.clip(((xy - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(xy - (a + t[..., None] * ab), axis=-1)


def _snap(cost: np.ndarray, xy: np.ndarray, p: np.ndarray) -> tuple[int, int, bool] | None:
    """(row, col, exact) of the crop's cell holding ``p`` when it is passable, else of the passable
    cell nearest ``p`` within :data:`SNAP_M`; None when there is none."""
    d = np.hypot(xy[..., 0] - p[0], xy[..., 1] - p[1])
    r, c = np.unravel_index(int(np.argmin(d)), d.shape)
    if np.isfinite(cost[r, c]):
        return int(r), int(c), True
    d = np.where(np.isfinite(cost), d, np.inf)
    r, c = np.unravel_index(int(np.argmin(d)), d.shape)
    return (int(r), int(c), False) if d[r, c] <= SNAP_M else None


def _cell_graph(cost: np.ndarray, res: float) -> coo_matrix:
    """8-connected graph of the passable cells (finite cost); an edge costs its length times the
    mean cost of its two cells."""
    rows, cols = cost.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, weight = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ca, cb = max(0, -dc), cols - max(0, dc)
        here = cost[:rows - dr, ca:cb]
        there = cost[dr:, ca + dc:cb + dc]
        ok = np.isfinite(here) & np.isfinite(there)
        src.append(idx[:rows - dr, ca:cb][ok])
        dst.append(idx[dr:, ca + dc:cb + dc][ok])
        weight.append(res * math.hypot(dr, dc) * (here[ok] + there[ok]) / 2)
    n = rows * cols
    return coo_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()


def _densify(a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    n = max(1, int(math.ceil(math.dist(a, b) / spacing)))
    return a + (b - a) * (np.arange(1, n + 1)[:, None] / n)


class DrivePlan:
    """The path the geometric driver follows: legs between consecutive targets (the start pose,
    the route's nodes, the goal pose), each planned in its corridor or, failing that, straight.

    ``episode`` plans on the episode's occupancy (novel obstacles blocked), ``layout`` on the
    static grid (None: the same). Where the layout has a path within the corridor and the
    episode's obstacles block it, the leg goes around them within ``detour_m`` of the segment:
    what the corridor rule tests is the map's edge, not the obstacles placed on a route.

    ``points [N, 2]`` with ``leg [N]`` (the index of the target each point leads to: 1 for the
    route's first node, ..., the last for the goal), ``straight``, the targets reached by a
    straight leg (no corridor path), ``detours``, those reached around novel obstacles, and
    ``passed``, the route's nodes where the robot cannot be (under a novel obstacle), which the leg
    from the node before to the node after passes.
    """

    def __init__(self, episode: CorridorPlanner, targets: np.ndarray, layout: CorridorPlanner | None = None,
                 detour_m: float = 8.0, spacing: float = 0.25) -> None:
        points, legs, self.straight, self.passed, self.detours = [targets[0][None]], [np.array([1])], [], [], []
        self.straight_m = 0.0  # metres of the straight legs
        here = targets[0]
        for k in range(1, len(targets)):
            if k < len(targets) - 1 and episode.blocked(targets[k]):
                # a node where the robot cannot be (under a novel obstacle): passed beside, the leg
                # to the next node planned in the corridor of the segment from here to it
                self.passed.append(k)
                continue
            path = episode.leg(here, targets[k])
            if path is None and layout is not None and detour_m > episode.corridor_m \
                    and layout.leg(here, targets[k]) is not None:
                widths = [w for w in (2 * episode.corridor_m, detour_m) if w <= detour_m]
                path = next((p for w in widths if (p := episode.leg(here, targets[k], w)) is not None), None)
                if path is not None:
                    self.detours.append(k)
            if path is None:
                self.straight.append(k)
                self.straight_m += math.dist(here, targets[k])
                path = np.vstack([here, _densify(here, targets[k], spacing)])
            points.append(path[1:])
            legs.append(np.full(len(path) - 1, k))
            here = path[-1]
        self.points = np.vstack(points)
        self.leg = np.concatenate(legs)[:len(self.points)]
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])


#: how far ahead the geometric driver watches the moving things (s), and the gap it keeps between
#: their footprints and the robot's centre (m: the robot's half diagonal, 0.42, and half a metre)
GIVE_WAY_AHEAD_S = np.arange(1, 25) * 0.25
GIVE_WAY_CLEARANCE_M = 0.95
GIVE_WAY_CLEAR_S = 1.0  # it drives on once nothing has come near for this long


def footprint_distance(movers: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``[T, K]``: from each of ``points [T, 2]`` to the footprints ``movers [T, K, 5]`` at the
    same time (x, y, yaw, half length, half width), 0 inside one."""
    c, s = np.cos(movers[..., 2]), np.sin(movers[..., 2])
    dx, dy = points[:, None, 0] - movers[..., 0], points[:, None, 1] - movers[..., 1]
    local = np.stack([c * dx + s * dy, c * dy - s * dx], -1)  # in the mover's own frame
    outside = np.maximum(np.abs(local) - movers[..., 3:5], 0.0)
    return np.linalg.norm(outside, axis=-1)


class GiveWay:
    """The geometric driver's care for the moving things, by ground truth (``"movers"``): where the
    path ahead would come within :data:`GIVE_WAY_CLEARANCE_M` of a vehicle or pedestrian in the
    next few seconds, it waits; where that one would reach the robot where it stands, it steps off
    that one's line to the nearest free point beside its path, and drives on once clear."""

    def __init__(self, world: MovingThings, free: Callable[[], PathNetwork], dt: float) -> None:
        self.world, self.free = world, free
        self.clear_steps = max(1, round(GIVE_WAY_CLEAR_S / dt))
        self.aside: np.ndarray | None = None  # the point it steps to, while giving way
        self.clear_for = 0  # control steps since anything came near

    def reset(self) -> None:
        self.aside, self.clear_for = None, 0

    def target(self, xy: np.ndarray, ahead: np.ndarray) -> np.ndarray | None:
        """None to drive on; else where to be now (``xy`` itself: wait). ``ahead [T, 2]``: where
        the robot would be at each of :data:`GIVE_WAY_AHEAD_S` if it drove on."""
        movers = np.asarray(self.world.movers(GIVE_WAY_AHEAD_S), np.float64)
        if movers.ndim != 3 or movers.shape[1] == 0:
            return None
        stay = np.broadcast_to(xy, (len(GIVE_WAY_AHEAD_S), 2))
        at_stay = footprint_distance(movers, stay)
        near = min(at_stay.min(), footprint_distance(movers, ahead).min()) < GIVE_WAY_CLEARANCE_M
        if self.aside is None and not near:
            return None
        if near:
            self.clear_for = 0
        else:
            self.clear_for += 1
            if self.clear_for >= self.clear_steps:
                self.aside = None
                return None
        if at_stay.min() >= GIVE_WAY_CLEARANCE_M:  # it passes by ahead: wait where it is safe
            return self.aside if self.aside is not None else np.asarray(xy, np.float64)
        if self.aside is None or footprint_distance(movers, np.broadcast_to(self.aside, stay.shape)).min() \
                < GIVE_WAY_CLEARANCE_M:
            self.aside = self._beside(xy, movers, at_stay)
        return self.aside

    def _beside(self, xy: np.ndarray, movers: np.ndarray, at_stay: np.ndarray) -> np.ndarray:
        t, k = np.unravel_index(int(np.argmin(at_stay)), at_stay.shape)
        x, y, yaw, _, half_w = movers[t, k]
        normal = np.array([-math.sin(yaw), math.cos(yaw)])
        side = 1.0 if float(normal @ (xy - (x, y))) >= 0 else -1.0
        for sign in (side, -side):  # off its line on the robot's side first
            for extra in (0.0, 0.5, 1.0, 1.5):
                offset = half_w + GIVE_WAY_CLEARANCE_M + 0.3 + extra - sign * float(normal @ (xy - (x, y)))
                point = xy + sign * normal * max(offset, 0.0)
                clear = footprint_distance(movers, np.broadcast_to(point, (len(movers), 2))).min()
                if self.free().is_free(point) and clear >= GIVE_WAY_CLEARANCE_M:
                    return point
        return np.asarray(xy, np.float64)


class OracleDriveNavigator(OracleGoalNavigator):
    """True start and goal nodes, the map's route, a geometric driver (see the module doc)."""

    def __init__(self, model: DeployedModel, tmap: TopologicalMap, config: NavigationConfig,
                 recovery: Recovery | None, world: EvaluationWorld, settings: DiagnosticMethodConfig,
                 gt_pose: np.ndarray, controller: Controller | None = None) -> None:
        # it never recovers, nor is it lost, and drives itself (the method's controller is not used)
        super().__init__(model, tmap, never_lost(config), None, world, settings, gt_pose)
        high = np.asarray(world.action_space.high, np.float64).reshape(-1)
        self.v_max, self.w_max = float(high[0]), float(high[1])
        self.oracle_route: tuple[int, ...] = ()
        self.drive_plan: DrivePlan | None = None
        self._progress = 0
        self._planners: dict[int, tuple[PathNetwork, CorridorPlanner]] = {}
        self.give_way: GiveWay | None = None
        if "movers" in world.ground_truth and isinstance(world, MovingThings):
            self.give_way = GiveWay(world, lambda: world.occupancy, 1.0 / float(world.control_rate_hz))

    def reset(self, *args: Any, **kwargs: Any) -> None:
        super().reset(*args, **kwargs)
        self.oracle_route, self.drive_plan, self._progress = (), None, 0
        if self.give_way is not None:
            self.give_way.reset()

    def _planner(self, grid: PathNetwork) -> CorridorPlanner:
        cached = self._planners.get(id(grid))
        if cached is None or cached[0] is not grid:
            s = self.settings
            if len(self._planners) > 8:
                self._planners.clear()
            cached = (grid, CorridorPlanner(grid, s.corridor_m, s.margin_m))
            self._planners[id(grid)] = cached
        return cached[1]

    def set_goal(self, goal_rgb: np.ndarray, goal_node: int | None = None) -> Localization:
        """Find the true goal and start nodes, plan the route once and the path along it."""
        goal = self.true_goal()
        pose = self.world.pose()
        if goal_node is None:
            self.goal_node, self.field = self.truth.goal_node(goal, pose, self.map)
        else:
            self.goal_node, self.field = int(goal_node), route_field(self.map, int(goal_node))
        start = self.truth.start_node(pose, np.isfinite(self.field.distance))
        route = self.field.route(start)
        self.oracle_route = tuple(route) if route[-1] == self.goal_node else ()
        self._progress = 0
        self.drive_plan = None
        if self.oracle_route:
            # the route's nodes and no further: the map gives the goal node, not the goal's pose
            targets = np.vstack([np.asarray(pose[:2], np.float64)[None], self.truth.xy[list(self.oracle_route)]])
            episode, layout = self.world.occupancy, self.world.grid
            self.drive_plan = DrivePlan(self._planner(episode), targets,
                                        None if episode is layout else self._planner(layout), self.settings.detour_m)
        return Localization(self.goal_node, float("nan"), False, "truth")

    def planned_route(self, rgb: np.ndarray, limit: int = 50) -> tuple[int, ...]:
        return self.oracle_route[:limit]

    def notes(self) -> dict[str, Any]:
        """What a trial's row says of the drive: the route's hops driven straight (no corridor path)."""
        plan = self.drive_plan
        return {"oracle_straight_hops": None if plan is None else len(plan.straight),
                "oracle_straight_m": None if plan is None else round(plan.straight_m, 2),
                "oracle_detours": None if plan is None else len(plan.detours)}

    def decide(self, rgb: np.ndarray, odom: np.ndarray | None = None) -> Decision:
        pose = self.world.pose()
        loc = Localization(self.truth.nearest(pose), float("nan"), False, "truth")
        plan = self.drive_plan
        if plan is None:  # the map has no route from here to the goal: nothing to follow
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, ())
        xy = np.asarray(pose[:2], np.float64)
        n = len(plan.points)
        # the nearest point a little ahead (never behind: a route may pass a place twice)
        ahead = int(np.searchsorted(plan.arc, plan.arc[self._progress] + 3.0 * self.settings.lookahead_m))
        window = plan.points[self._progress:max(ahead, self._progress + 1) + 1]
        self._progress += int(np.argmin(np.hypot(*(window - xy).T)))
        self._progress = min(self._progress, n - 1)
        if math.dist(xy, plan.points[-1]) < REACHED_M:  # the end, and the judge has not seen the goal
            return Decision(np.zeros(2, np.float32), "arrived", loc, None, ())
        t = int(np.searchsorted(plan.arc, plan.arc[self._progress] + self.settings.lookahead_m))
        target = plan.points[min(max(t, self._progress + 1), n - 1)]
        aside = None
        if self.give_way is not None:
            s = self.settings
            along = plan.arc[self._progress] + s.speed_m_s * np.minimum(GIVE_WAY_AHEAD_S, 3.0)
            ahead = plan.points[np.minimum(np.searchsorted(plan.arc, along), n - 1)]
            aside = self.give_way.target(xy, ahead)
        if aside is None:
            v, w = self._pursue(pose, target, math.dist(xy, plan.points[-1]))
        elif math.dist(xy, aside) < 0.3:  # waiting
            v, w = 0.0, 0.0
        else:
            v, w = self._pursue(pose, aside, math.dist(xy, aside))
        k = int(plan.leg[min(self._progress + 1, n - 1)])  # the target this stretch leads to
        waypoint = self.oracle_route[k - 1] if k - 1 < len(self.oracle_route) else self.goal_node
        route = self.oracle_route[min(k - 1, len(self.oracle_route) - 1):]
        return Decision(np.array([v, w], np.float32), "navigate", loc, waypoint, route)

    def _pursue(self, pose: Pose, target: np.ndarray, to_end_m: float) -> tuple[float, float]:
        """Pure pursuit: steer by the heading error, slow in bends, turn on the spot when facing
        away, slow down toward the end of the path."""
        s = self.settings
        error = float(wrap(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2]))
        w = s.heading_gain * error
        v = s.speed_m_s * max(0.0, math.cos(error)) if abs(error) < 1.2 else 0.0
        v = min(v, 0.3 + to_end_m)
        return float(np.clip(v, -self.v_max, self.v_max)), float(np.clip(w, -self.w_max, self.w_max))


ORACLES: dict[str, type[Navigator]] = {"drive": OracleDriveNavigator, "localize": OracleLocalizeNavigator,
                                       "pose": OraclePoseNavigator, "goal": OracleGoalNavigator}


def oracle_navigator(settings: DiagnosticMethodConfig, method: str, model: DeployedModel, tmap: TopologicalMap,
                     config: NavigationConfig, recovery: Recovery | None, world: Any, world_name: str,
                     map_name: str, controller: Controller | None = None) -> Navigator:
    """The navigator of diagnostic ``method`` (settings ``settings``) in ``world``; a ConfigError
    in one line for a world without the ground truth it reads or a map without ``gt_pose``."""
    sim = ground_truth_world(world, world_name, method, settings.diagnostic)
    gt_pose = check_map(tmap, method, map_name)
    return ORACLES[settings.diagnostic](model, tmap, config, recovery, sim, settings, gt_pose,  # type: ignore[call-arg]
                                        controller)


def trial_routes(tmap: TopologicalMap, trials: list[dict[str, Any]], far_m: float = FAR_M) -> list[dict[str, Any]]:
    """For each trial (``start``, ``goal`` poses), the map's route between its true start and goal
    nodes as the oracle rows choose them (:class:`NodeTruth`, default settings): hops, longest hop
    (m, ground truth), whether any hop is over ``far_m``, the route's length by ground truth and
    its ``stretch``: that length over the shortest drive between the same nodes that ground truth
    knows (:func:`truth_graph`; a route the map makes long leads the robot away from its goal,
    which the routed share does not show) (``scaleframe map info --trials``)."""
    defaults = DiagnosticMethodConfig(diagnostic="drive")
    if tmap.gt_pose is None:
        raise ConfigError("trial routes need a map with ground-truth node poses (built from a simulated dataset)")
    gt = np.asarray(tmap.gt_pose, np.float64)
    truth = NodeTruth(gt, defaults.heading_tolerance_rad, defaults.heading_slack_m)
    known = truth_graph(tmap).tocoo()
    known = csr_matrix((np.hypot(*(gt[known.row, :2] - gt[known.col, :2]).T) + 1e-3, (known.row, known.col)),
                          shape=known.shape)
    out = []
    for t in trials:
        goal, field = truth.goal_node(t["goal"], t["start"], tmap)
        start = truth.start_node(t["start"], np.isfinite(field.distance))
        row: dict[str, Any] = {"trial_id": t.get("trial_id"), "start_node": start, "goal_node": goal,
                               "goal_node_m": truth.distance(goal, t["goal"])}
        if not field.reachable(start):
            out.append({**row, "routable": False, "hops": 0, "longest_hop_m": None, "far_hop": False})
            continue
        hops = route_hops(tmap, field.route(start))
        longest = float(hops.max()) if len(hops) else 0.0
        shortest = float(dijkstra(known, indices=start)[goal])
        length = float(hops.sum())
        out.append({**row, "routable": True, "hops": int(len(hops)), "longest_hop_m": round(longest, 2),
                    "far_hop": longest > far_m, "cost": round(float(field.distance[start]), 2),
                    "length_m": round(length, 2),
                    "stretch": round(length / max(shortest, 1.0), 3) if np.isfinite(shortest) else None})
    return out
