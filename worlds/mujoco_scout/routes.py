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
