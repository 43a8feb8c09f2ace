"""Routes on a scenario: occupancy grid, shortest paths, and start / goal sampling.

The public API the behaviour policy and the evaluation use:

- :class:`OccupancyGrid` (``OccupancyGrid.from_layout(layout)``): where the robot's centre may
  be (``free``), and the drivable path network (``paths``), on a 0.25 m grid;
- :class:`RoutePlanner`: 8-connected Dijkstra on the grid; ``route(start, goal)`` gives a
  :class:`Route` (waypoints (x, y) and length in m), ``distance_field(goal)`` the geodesic
  distance from every cell;
- :func:`sample_pose` (on or off the paths) and :func:`sample_route` (start / goal pairs whose
  route length falls in a difficulty band, the paper's < 50, 50-150, 150-200 m times ``scale``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np
from scaleframe_worlds.mujoco_scout.layout import GRID_RES, Layout
from scaleframe_worlds.mujoco_scout.robot.scout_mini import SCOUT_MINI
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from scaleframe.errors import ConfigError

Pose = tuple[float, float, float]
#: the paper's difficulty bands in m at scale 1 (Table I); easy starts at 10 m so it is a route
DIFFICULTIES: dict[str, tuple[float, float]] = {
    "easy": (10.0, 50.0),
    "medium": (50.0, 150.0),
    "hard": (150.0, 200.0),
}
ROBOT_RADIUS = math.hypot(SCOUT_MINI.length, SCOUT_MINI.width) / 2  # m, obstacle inflation


def difficulty_band(difficulty: str, scale: float = 1.0) -> tuple[float, float]:
    """Route-length band (m) of a difficulty, shrunk with the scenario."""
    if difficulty not in DIFFICULTIES:
        raise ConfigError(f"difficulty {difficulty!r} is unknown; use one of "
                          f"{', '.join(DIFFICULTIES)}")
    lo, hi = DIFFICULTIES[difficulty]
    return lo * scale, hi * scale


@dataclass(frozen=True)
class Route:
    """A shortest route: waypoints ``float64 [N, 2]`` from start to goal, length in m."""

    waypoints: np.ndarray
    length: float
    start: Pose
    goal: Pose


class OccupancyGrid:
    """Boolean grids (row = y, column = x) over the scenario, ``res`` m per cell.

    ``free``: the robot's centre can be here (obstacles inflated by the robot's half-diagonal),
    reachable from the path network; ``paths``: free and on a path, road or paved square.
    """

    def __init__(self, free: np.ndarray, paths: np.ndarray, origin: tuple[float, float],
                 res: float = GRID_RES) -> None:
        self.res = res
        self.origin = origin  # world (x, y) of the corner of cell (0, 0)
        free = free.astype(bool)
        # keep only the free space connected to the paths: a start there can reach a goal
        n, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
        on_paths = np.unique(labels[free & paths.astype(bool)])
        on_paths = on_paths[on_paths > 0]
        self.free = np.isin(labels, on_paths) & free
        self.paths = self.free & paths.astype(bool)
        self.shape = self.free.shape

    @classmethod
    def from_layout(cls, layout: Layout, extra_obstacles: Iterable[np.ndarray] = (),
                    robot_radius: float = ROBOT_RADIUS) -> OccupancyGrid:
        """The grid of a layout; ``extra_obstacles`` are footprints (corners [K, 2], world m)."""
        blocked = layout.obstacle_mask()
        for corners in extra_obstacles:
            pts = np.round(layout.to_cell(corners) * 16).astype(np.int32)
            cv2.fillPoly(blocked, [pts], 1, cv2.LINE_8, shift=4)
        k = int(math.ceil(robot_radius / GRID_RES))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
        free = cv2.dilate(blocked, disc) == 0
        w, h = layout.size
        return cls(free, layout.paved_mask().astype(bool), (-w / 2, -h / 2))

    def to_cell(self, xy: Iterable[float]) -> tuple[int, int]:
        """World (x, y) -> (row, column), clipped to the grid."""
        x, y = list(xy)[:2]
        c = int(np.clip((x - self.origin[0]) / self.res, 0, self.shape[1] - 1))
        r = int(np.clip((y - self.origin[1]) / self.res, 0, self.shape[0] - 1))
        return r, c

    def to_world(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Cell centres -> world ``[N, 2]``."""
        return np.stack([self.origin[0] + (np.asarray(cols) + 0.5) * self.res,
                         self.origin[1] + (np.asarray(rows) + 0.5) * self.res], -1)

    def is_free(self, xy: Iterable[float]) -> bool:
        return bool(self.free[self.to_cell(xy)])

    def on_path(self, xy: Iterable[float]) -> bool:
        return bool(self.paths[self.to_cell(xy)])


class RoutePlanner:
    """8-connected Dijkstra on an occupancy grid (on the path network, or all free space)."""

    def __init__(self, grid: OccupancyGrid, paths_only: bool = True) -> None:
        self.grid = grid
        self.mask = grid.paths if paths_only else grid.free
        self.graph = _grid_graph(self.mask, grid.res)

    def _index(self, xy: Iterable[float]) -> int:
        r, c = self.grid.to_cell(xy)
        if not self.mask[r, c]:
            r, c = _nearest(self.mask, r, c)
        return r * self.mask.shape[1] + c

    def distance_field(self, goal: Iterable[float]) -> np.ndarray:
        """Geodesic distance (m) from every cell to ``goal`` (inf where unreachable), [rows, cols]."""
        goal = list(goal)
        dist = dijkstra(self.graph, directed=False, indices=self._index(goal))
        field = dist.reshape(self.mask.shape)
        # the goal itself is off the cell centre: count the step from the centre to it
        centre = self.grid.to_world(*np.unravel_index(self._index(goal), self.mask.shape))
        return field + float(np.hypot(*(centre - goal[:2])))

    def geodesic(self, field: np.ndarray, xy: Iterable[float]) -> float:
        """Geodesic distance (m) from ``xy`` to the goal of ``field``."""
        xy = list(xy)[:2]
        i = self._index(xy)
        r, c = np.unravel_index(i, self.mask.shape)
        centre = self.grid.to_world(r, c)
        return float(field[r, c] + np.hypot(*(centre - xy)))

    def route(self, start: Iterable[float], goal: Iterable[float]) -> Route | None:
        """The shortest route from ``start`` to ``goal`` (poses or points); None if unreachable."""
        start, goal = tuple(start), tuple(goal)
        i, j = self._index(start), self._index(goal)
        dist, pred = dijkstra(self.graph, directed=False, indices=i, return_predecessors=True)
        if not np.isfinite(dist[j]):
            return None
        chain = [j]
        while chain[-1] != i:
            chain.append(int(pred[chain[-1]]))
        rows, cols = np.unravel_index(np.array(chain[::-1]), self.mask.shape)
        cells = self.grid.to_world(rows, cols)
        ends = float(np.hypot(*(cells[0] - start[:2])) + np.hypot(*(cells[-1] - goal[:2])))
        points = np.vstack([start[:2], _simplify(cells), goal[:2]])
        return Route(points, float(dist[j]) + ends, _pose(start), _pose(goal))


def _pose(p: tuple) -> Pose:
    return (float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else 0.0)


def _simplify(cells: np.ndarray) -> np.ndarray:
    # cell centres every 0.25 m are too many waypoints for a follower: keep the bends
    if len(cells) < 3:
        return cells
    approx = cv2.approxPolyDP(cells.astype(np.float32)[:, None, :], GRID_RES, False)
    return approx[:, 0, :].astype(np.float64)


def _grid_graph(mask: np.ndarray, res: float) -> coo_matrix:
    rows, cols = mask.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, weight = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = mask[max(0, -dr):rows - max(0, dr), max(0, -dc):cols - max(0, dc)]
        b = mask[max(0, dr):, max(0, dc):cols + min(0, dc) or None][:a.shape[0], :a.shape[1]]
        ia = idx[max(0, -dr):rows - max(0, dr), max(0, -dc):cols - max(0, dc)]
        ib = idx[max(0, dr):, max(0, dc):cols + min(0, dc) or None][:a.shape[0], :a.shape[1]]
        both = a & b
        src.append(ia[both])
        dst.append(ib[both])
        weight.append(np.full(int(both.sum()), res * math.hypot(dr, dc)))
    n = rows * cols
    return coo_matrix((np.concatenate(weight), (np.concatenate(src), np.concatenate(dst))),
                      shape=(n, n)).tocsr()


def _nearest(mask: np.ndarray, r: int, c: int) -> tuple[int, int]:
    rr, cc = np.nonzero(mask)
    if len(rr) == 0:
        raise ValueError("the grid has no free cell")
    k = int(np.argmin((rr - r) ** 2 + (cc - c) ** 2))
    return int(rr[k]), int(cc[k])


# ------------------------------------------------------------------------------------------------
# Sampling
# ------------------------------------------------------------------------------------------------


def sample_pose(rng: np.random.Generator, grid: OccupancyGrid, on_path: bool = True,
                min_offset: float = 2.0, max_offset: float = 8.0) -> Pose:
    """A random pose on the path network, or off it (``min_offset``-``max_offset`` m away)."""
    if on_path:
        mask = grid.paths
    else:
        off = (~grid.paths).astype(np.uint8)
        away = cv2.distanceTransform(off, cv2.DIST_L2, 5) * grid.res
        mask = grid.free & (away >= min_offset) & (away <= max_offset)
        if not mask.any():  # a small scenario has little room beside its paths
            mask = grid.free & ~grid.paths
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        raise ValueError("no cell to sample a pose from")
    k = int(rng.integers(len(rows)))
    x, y = grid.to_world(rows[k], cols[k]) + rng.uniform(-0.4, 0.4, 2) * grid.res
    return float(x), float(y), float(rng.uniform(-math.pi, math.pi))


def sample_route(rng: np.random.Generator, planner: RoutePlanner, difficulty: str,
                 scale: float = 1.0, tries: int = 20) -> Route:
    """A start / goal pair on the paths whose shortest route length is in the difficulty band.

    The start faces along the route and the goal along its last stretch, as a robot driving it
    would see them.
    """
    lo, hi = difficulty_band(difficulty, scale)
    grid = planner.grid
    for _ in range(tries):
        sx, sy, _ = sample_pose(rng, grid, on_path=True)
        field = planner.distance_field((sx, sy))
        band = planner.mask & (field >= lo) & (field <= hi)
        rows, cols = np.nonzero(band)
        if len(rows) == 0:
            continue
        k = int(rng.integers(len(rows)))
        gx, gy = grid.to_world(rows[k], cols[k])
        route = planner.route((sx, sy), (gx, gy))
        if route is None or not lo <= route.length <= hi:
            continue
        start = (sx, sy, _heading(route.waypoints, 0))
        goal = (float(gx), float(gy), _heading(route.waypoints, -1))
        return Route(route.waypoints, route.length, start, goal)
    raise ConfigError(f"no {difficulty} route ({lo:.0f}-{hi:.0f} m) found in this scenario; "
                      "use a larger world.scale or an easier difficulty")


def _heading(points: np.ndarray, end: int, look: float = 3.0) -> float:
    """Yaw along the route at its start (end=0) or at its goal (end=-1)."""
    pts = points if end == 0 else points[::-1]
    anchor = pts[0]
    for p in pts[1:]:
        if np.hypot(*(p - anchor)) >= look:
            break
    d = (p - anchor) if end == 0 else (anchor - p)
    return float(math.atan2(d[1], d[0])) if np.any(d) else 0.0


# ------------------------------------------------------------------------------------------------
# The path network as a graph, and a tour that drives each of its segments both ways
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathNetwork:
    """The scenario's paths as a graph: ``nodes`` ``float [K, 2]`` (ends, junctions, crossings)
    and ``edges`` (u, v, polyline ``float [M, 2]`` from node u to node v), in world m."""

    nodes: np.ndarray
    edges: list[tuple[int, int, np.ndarray]]


def path_network(layout: Layout, merge_m: float = 0.75) -> PathNetwork:
    """The graph of ``layout.paths``: polylines cut where they cross, and where a path ends on
    (or beside, within half the other's width) another one; such an end gets a short connector
    to the other path's centre line. Ends, cuts and vertices within ``merge_m`` are one node."""
    lines = []
    for path in layout.paths:
        pts = np.asarray(path.points, dtype=np.float64)
        if path.closed:
            pts = np.vstack([pts, pts[:1]])
        lines.append((pts, float(path.width), bool(path.closed)))
    arcs = [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))]) for p, _, _ in lines]
    cuts: list[list[float]] = [[0.0, float(a[-1])] for a in arcs]
    connectors: list[tuple[np.ndarray, np.ndarray]] = []
    for a, (pa, _, _) in enumerate(lines):
        for b in range(a + 1, len(lines)):
            for sa, sb in _crossings(pa, lines[b][0]):
                cuts[a].append(float(arcs[a][int(sa)] + (sa % 1) * (arcs[a][int(sa) + 1] - arcs[a][int(sa)])))
                cuts[b].append(float(arcs[b][int(sb)] + (sb % 1) * (arcs[b][int(sb) + 1] - arcs[b][int(sb)])))
    # an open path ending on or beside another path joins it there
    for a, (pa, _, closed) in enumerate(lines):
        if closed:
            continue
        for end in (pa[0], pa[-1]):
            for b, (pb, wb, _) in enumerate(lines):
                if b == a:
                    continue
                dist, at, foot = _project(pb, arcs[b], end)
                if dist <= wb / 2 + 0.5:
                    cuts[b].append(at)
                    if dist > 1e-6:
                        connectors.append((end, foot))
    nodes: list[np.ndarray] = []

    def node(p: np.ndarray) -> int:
        for k, q in enumerate(nodes):
            if np.hypot(*(q - p)) <= merge_m:
                return k
        nodes.append(np.asarray(p, dtype=np.float64))
        return len(nodes) - 1

    edges: list[tuple[int, int, np.ndarray]] = []
    for (pts, _, _), arc, cut in zip(lines, arcs, cuts, strict=True):
        marks = np.unique(np.round(np.clip(cut, 0.0, arc[-1]), 6))
        for s0, s1 in zip(marks[:-1], marks[1:], strict=True):
            inner = pts[(arc > s0 + 1e-6) & (arc < s1 - 1e-6)]
            piece = np.vstack([_at(pts, arc, s0), inner, _at(pts, arc, s1)])
            u, v = node(piece[0]), node(piece[-1])
            if u == v and s1 - s0 < 2 * merge_m:
                continue  # a sliver between two cuts that are one junction
            edges.append((u, v, piece))
    for end, foot in connectors:
        u, v = node(end), node(foot)
        if u != v:
            edges.append((u, v, np.array([end, foot])))
    return PathNetwork(np.asarray(nodes).reshape(-1, 2), edges)


def _crossings(pa: np.ndarray, pb: np.ndarray) -> list[tuple[float, float]]:
    """Where polylines a and b cross: (segment index + fraction) on each."""
    out = []
    for i in range(len(pa) - 1):
        p, r = pa[i], pa[i + 1] - pa[i]
        for j in range(len(pb) - 1):
            q, s = pb[j], pb[j + 1] - pb[j]
            denom = r[0] * s[1] - r[1] * s[0]
            if abs(denom) < 1e-12:
                continue  # parallel: an overlap is no crossing
            t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / denom
            u = ((q[0] - p[0]) * r[1] - (q[1] - p[1]) * r[0]) / denom
            if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                out.append((i + min(t, 1 - 1e-9), j + min(u, 1 - 1e-9)))
    return out


def _project(pts: np.ndarray, arc: np.ndarray, p: np.ndarray) -> tuple[float, float, np.ndarray]:
    """(distance, arc position, foot) of the point of polyline ``pts`` nearest to ``p``."""
    best = (math.inf, 0.0, pts[0])
    for i in range(len(pts) - 1):
        d = pts[i + 1] - pts[i]
        n2 = float(d @ d)
        t = 0.0 if n2 == 0 else float(np.clip((p - pts[i]) @ d / n2, 0.0, 1.0))
        foot = pts[i] + t * d
        dist = float(np.hypot(*(p - foot)))
        if dist < best[0]:
            best = (dist, float(arc[i] + t * (arc[i + 1] - arc[i])), foot)
    return best


def _at(pts: np.ndarray, arc: np.ndarray, s: float) -> np.ndarray:
    i = int(np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(pts) - 2))
    span = arc[i + 1] - arc[i]
    return pts[i] + (pts[i + 1] - pts[i]) * ((s - arc[i]) / span if span > 0 else 0.0)


@dataclass(frozen=True)
class PathTour:
    """A closed drive over every edge of the path network once in each direction.

    ``points`` ``float [N, 2]`` at most ``spacing`` m apart (the drive goes on from the last back
    to the first); ``s`` the distance driven to each point, ``length`` the whole tour's;
    ``stop[k]``: the drive turns sharply at point k (a turn-around on the spot at a dead end or
    a junction, or a turn of more than 60 degrees), so a driver must reach it before turning.
    """

    points: np.ndarray
    s: np.ndarray
    stop: np.ndarray
    length: float

    def index_at(self, s: float) -> int:
        """The index of the tour point at distance ``s`` (taken around the loop)."""
        return int(np.clip(np.searchsorted(self.s, s % self.length, side="right") - 1, 0, len(self.s) - 1))

    def distance(self, k: int) -> float:
        """Distance driven to point ``k``, counting whole laps for ``k >= N``."""
        laps, i = divmod(k, len(self.points))
        return laps * self.length + float(self.s[i])

    def heading(self, k: int) -> float:
        """Yaw of the drive at point ``k``."""
        n = len(self.points)
        d = self.points[(k + 1) % n] - self.points[k % n]
        return float(math.atan2(d[1], d[0]))


def path_tour(network: PathNetwork, planner: RoutePlanner, rng: np.random.Generator,
              junction_uturn: float = 0.3, spacing: float = 0.5) -> PathTour:
    """A tour of ``network`` that drives every edge once each way (an Euler circuit of the graph
    with every edge doubled, which exists because every node then has as many ways out as in).

    The walk goes straight on where it can; at a junction it comes back along the edge it came
    by, turning around on the spot, ``junction_uturn`` of the times it may (and always at a dead
    end), so the data joins both headings at one place by driving. Separate parts of the network
    are joined by shortest routes on the grid.
    """
    n_nodes = len(network.nodes)
    parent = list(range(n_nodes))

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    # arc 2e drives edge e from u to v, arc 2e + 1 back
    heads, polys, out = [], [], [[] for _ in range(n_nodes)]
    for e, (u, v, poly) in enumerate(network.edges):
        parent[root(u)] = root(v)
        heads += [v, u]
        polys += [poly, poly[::-1]]
        out[u].append(2 * e)
        out[v].append(2 * e + 1)
    used = np.zeros(len(heads), bool)

    def yaw(poly: np.ndarray, end: int) -> float:
        d = poly[1] - poly[0] if end == 0 else poly[-1] - poly[-2]
        return math.atan2(d[1], d[0])

    def circuit(start: int) -> list[int]:
        stack: list[tuple[int, int]] = [(start, -1)]
        done: list[int] = []
        while stack:
            v, came = stack[-1]
            free = [a for a in out[v] if not used[a]]
            if not free:
                stack.pop()
                if came >= 0:
                    done.append(came)
                continue
            back = came ^ 1 if came >= 0 else -1
            if back in free and (len(free) == 1 or (len(out[v]) >= 3 and rng.random() < junction_uturn)):
                pick = back
            elif came < 0:
                pick = free[0]
            else:
                h = yaw(polys[came], -1)
                pick = min((a for a in free if a != back), key=lambda a: abs(_wrap(yaw(polys[a], 0) - h)))
            used[pick] = True
            stack.append((heads[pick], pick))
        return done[::-1]

    parts = []
    for comp in sorted({root(u) for u, _, _ in network.edges}):
        start = min(u for u, _, _ in network.edges if root(u) == comp)
        parts.append((start, circuit(start)))
    chain: list[np.ndarray] = []
    for k, (start, arcs) in enumerate(parts):
        chain += [polys[a] for a in arcs]
        if len(parts) > 1:  # over to the next part, and from the last back to the first
            nxt = network.nodes[parts[(k + 1) % len(parts)][0]]
            route = planner.route(network.nodes[start], nxt)
            chain.append(route.waypoints if route is not None else np.array([network.nodes[start], nxt]))
    pts = np.vstack(chain) if chain else np.zeros((0, 2))
    if len(pts) == 0:
        raise ValueError("the scenario has no paths to tour")
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
    pts = pts[keep]
    if len(pts) > 1 and np.hypot(*(pts[-1] - pts[0])) <= 1e-6:
        pts = pts[:-1]  # a closed loop: the first point follows the last
    # the turn at each vertex, between the way in and the way out (around the loop)
    d_in = pts - np.roll(pts, 1, axis=0)
    d_out = np.roll(pts, -1, axis=0) - pts
    turn = np.abs(np.arctan2(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0],
                             (d_in * d_out).sum(1)))
    dense, stop = [], []
    for i in range(len(pts)):
        a, b = pts[i], pts[(i + 1) % len(pts)]
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        dense += [a + (b - a) * (j / n) for j in range(n)]
        stop += [bool(turn[i] > math.radians(60))] + [False] * (n - 1)
    dense_pts = np.asarray(dense)
    step = np.hypot(*(np.roll(dense_pts, -1, axis=0) - dense_pts).T)
    s = np.concatenate([[0.0], np.cumsum(step[:-1])])
    return PathTour(dense_pts, s, np.asarray(stop), float(step.sum()))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
