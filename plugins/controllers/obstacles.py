"""What the pose controller must not drive into: unfamiliar ground ahead, seen in the frame.

Novel obstacles (a parked car, a barrier, a bin) never appear in the logs, so nothing labels them;
what the logs do show is every patch of the near field the robot has seen, by the row of the image
it was seen in. A patch of the lower image (the lower half of the grid of 8 x 8 patches) that
looks like none of them (its nearest neighbours among the data's patches are the pose controller's
``NOVEL`` times farther than the data's own neighbours are, at the 99th percentile of that row) is
where the robot has never been able to see ground: it is treated as blocked, from the ground
distance of the lowest such patch in its column outward (a column of the image is a bearing, a row
a distance on the ground plane). This is SCALE's anti-novelty at the scale of patches, and learns
from what a robot's log has (frames; the camera's mounting). The blocked points are kept in the
odometry frame for ``MEMORY_FRAMES`` frames, so that an obstacle the robot turned away from is still
avoided as it passes it; a remembered point is forgotten where a later frame shows familiar ground
in its place.

How the controller gets round: while blocked points lie near the way ahead it follows the
:class:`NavigationField`, the cost to go to a route node a few metres on around them (Dijkstra on
a grid about the robot; the route's corridor costs less than the ground off it, and the side of
the obstacle it took less than the other, so that it does not turn back and forth as it sees more
of a car), pursuing the point a metre down it. Where the field does not take over or finds nothing
clear (the ``arcs`` rule) it keeps pure pursuit's command while its next
``CHECK_S`` seconds pass ``clearance_m`` clear of every blocked point; otherwise the clear arc
nearest it, a little slower; otherwise the clear command of a small dynamic window (two slower
speeds, eleven turn rates) that ends nearest a route node a few metres on, facing it; and when
nothing is clear it turns on the spot, the way it turned last.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import cv2
import numpy as np
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from torch import nn

#: patch size (pixels) of the grid the frame is cut into
PATCH = 8


def patch_features(rgb: np.ndarray, rows: range | None = None) -> np.ndarray:
    """``uint8 [B, S, S, 3]`` -> ``float32 [B, R, S/8, 7]`` per 8 x 8 patch of the grid's ``rows``
    (all by default): mean and spread of the log-chromaticity (r - g, b - g) and of the intensity
    relative to the frame's mean (so a darker or brighter scene looks alike), and the mean
    gradient (texture)."""
    g = PATCH
    b, h, w, _ = rgb.shape
    rows = range(h // g) if rows is None else rows
    lg = np.log(rgb.astype(np.float32) / 255.0 + 0.02)
    frame_mean = lg.mean(axis=(1, 2, 3))[:, None, None, None]  # the frame's mean log-intensity
    part = slice(rows.start * g, rows.stop * g)
    lg, x = lg[:, part], rgb[:, part].astype(np.float32) / 255.0 + 0.02
    intensity = lg.mean(-1, keepdims=True) - frame_mean
    chans = np.concatenate([lg[..., :1] - lg[..., 1:2], lg[..., 2:3] - lg[..., 1:2], intensity], -1)
    n = len(rows)
    cells = chans.reshape(b, n, g, w // g, g, 3)
    gray = x.mean(-1)
    grad = (np.abs(np.diff(gray, axis=2, append=gray[:, :, -1:])) + np.abs(np.diff(gray, axis=1, append=gray[:, -1:])))
    grad = grad.reshape(b, n, g, w // g, g).mean(axis=(2, 4))[..., None]
    return np.concatenate([cells.mean(axis=(2, 4)), cells.std(axis=(2, 4)), 4.0 * grad], -1).astype(np.float32)


class Camera:
    """The forward camera's ground-plane geometry: ``height_m`` above the ground, ``forward_m`` ahead
    of the base centre, pitched ``pitch_deg`` down, ``hfov_deg`` across a square ``size`` frame."""

    def __init__(self, size: int, hfov_deg: float, height_m: float, forward_m: float, pitch_deg: float) -> None:
        self.size, self.height, self.forward = size, height_m, forward_m
        self.pitch = math.radians(pitch_deg)
        self.focal = (size / 2) / math.tan(math.radians(hfov_deg) / 2)

    def ground(self, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (continuous, 0 at the top-left corner) -> the ground point (x ahead,
        y left) seen there, in metres; inf where the ray does not reach the ground."""
        up = -(np.asarray(row, np.float64) - self.size / 2) / self.focal
        right = (np.asarray(col, np.float64) - self.size / 2) / self.focal
        dx = math.cos(self.pitch) + up * math.sin(self.pitch)
        dz = -math.sin(self.pitch) + up * math.cos(self.pitch)
        hits = dz < -1e-6
        t = np.where(hits, self.height / np.maximum(-dz, 1e-6), 0.0)
        return (np.where(hits, self.forward + t * dx, np.inf),
                np.where(hits, -t * right, np.inf))

class ObstacleModel(nn.Module):
    """Patch novelty of the near field against the data's patches (its buffers are saved in the bundle)."""

    def __init__(self, reference: int, features: int = 7, rows: int = 8) -> None:
        super().__init__()
        self.register_buffer("reference", torch.zeros(reference, features + rows))
        self.register_buffer("feature_std", torch.ones(features))
        self.register_buffer("scale", torch.ones(rows))  # per row of the grid
        self.rows = rows

    def _features(self, rgb: np.ndarray, rows: range, raw: torch.Tensor | None = None) -> torch.Tensor:
        """``[B, len(rows), C, F + rows]``: scaled patch features with the row (one-hot, weight 3);
        ``raw``: the frames' ``patch_features`` when already computed."""
        f = (torch.from_numpy(patch_features(rgb, rows)) if raw is None else raw) / self.feature_std
        onehot = torch.zeros(*f.shape[:3], self.rows)
        for i, r in enumerate(rows):
            onehot[:, i, :, min(r, self.rows - 1)] = 3.0  # rows past the one-hot's share its last
        return torch.cat([f, onehot], -1)

    def fit(self, rgb: np.ndarray, rows: range, rng: np.random.Generator, k: int = 5) -> dict[str, float]:
        """Reference patches of frames ``rgb`` (already sampled and distorted as wanted): every
        patch of ``rows``."""
        raw = torch.from_numpy(patch_features(rgb, rows))
        self.feature_std.copy_(raw.reshape(-1, 7).std(0).clamp(min=1e-3))
        feats = self._features(rgb, rows, raw).reshape(-1, 7 + self.rows)
        n = len(self.reference)  # a small dataset repeats patches (the buffer's size is the config's)
        pick = rng.permutation(len(feats))[:n] if len(feats) >= n else rng.choice(len(feats), size=n)
        pick = torch.from_numpy(pick)
        self.reference.copy_(feats[pick])
        # each row's scale: a high quantile of the data's own kNN distances in that row (the
        # horizon's row holds far more variety than the ground just ahead)
        row_of = feats[:, 7:].argmax(-1)
        probe = torch.from_numpy(rng.permutation(len(feats))[:6000])
        k = min(k, n - 1)
        own = torch.cdist(feats[probe], self.reference).topk(k + 1, largest=False).values[:, 1:].mean(1)
        out = {"stage4_obstacle_reference_patches": float(len(self.reference))}
        for r in sorted({min(r, self.rows - 1) for r in rows}):
            mine = own[row_of[probe] == r]
            if len(mine):
                self.scale[r] = mine.quantile(0.99).clamp(min=1e-6)
                out[f"stage4_obstacle_scale_row{r}"] = float(self.scale[r])
        return out

    @torch.no_grad()
    def novelty(self, rgb: np.ndarray, rows: range, k: int = 5) -> np.ndarray:
        """``uint8 [S, S, 3]`` -> ``[len(rows), S/8]``: each patch's kNN distance over the data's own."""
        f = self._features(rgb[None], rows)[0]
        d = torch.cdist(f.reshape(-1, f.shape[-1]), self.reference).topk(k, largest=False).values.mean(1)
        scale = self.scale[[min(r, self.rows - 1) for r in rows]]
        return (d.reshape(f.shape[0], f.shape[1]) / scale[:, None]).numpy()


def blocked_points(novelty: np.ndarray, rows: range, camera: Camera, threshold: float) -> np.ndarray:
    """``[P, 2]`` ground points (robot frame) where each column's lowest novel patch stands."""
    points = []
    for c in range(novelty.shape[1]):
        novel = np.nonzero(novelty[:, c] > threshold)[0]
        if len(novel) == 0:
            continue
        r = rows.start + int(novel.max())  # the lowest (nearest) novel patch of the column
        for col in (c * PATCH + 1.0, (c + 0.5) * PATCH, (c + 1) * PATCH - 1.0):  # its bottom edge
            x, y = camera.ground(np.array([(r + 1) * PATCH - 0.5]), np.array([col]))
            if np.isfinite(x[0]):
                points.append((float(x[0]), float(y[0])))
    return np.asarray(points, np.float64).reshape(-1, 2)


def familiar_points(novelty: np.ndarray, rows: range, camera: Camera, threshold: float,
                    within_m: float) -> np.ndarray:
    """``[P, 2]`` ground points (robot frame) the frame shows as familiar ground: the centres of the
    patches nearer than each column's lowest novel patch (all of a column with none), within
    ``within_m`` metres. What lies beyond a novel patch is hidden behind it, and says nothing."""
    r_idx, c_idx = np.meshgrid(np.arange(novelty.shape[0]), np.arange(novelty.shape[1]), indexing="ij")
    novel = novelty > threshold
    lowest = np.where(novel.any(axis=0), novel.shape[0] - 1 - np.argmax(novel[::-1], axis=0), -1)
    free = r_idx > lowest[None, :]
    x, y = camera.ground((rows.start + r_idx[free] + 0.5) * PATCH, (c_idx[free] + 0.5) * PATCH)
    keep = np.isfinite(x) & (np.hypot(x, y) <= within_m)
    return np.stack([x[keep], y[keep]], -1).reshape(-1, 2)


class NavigationField:
    """The cost to go (m) to a goal around what is blocked, over a square window ``2 radius_m``
    across centred on the robot (its frame), on cells of ``resolution_m``: the shortest
    8-connected path's length (Dijkstra from the goal), each cell's length weighted by how near it
    lies to a blocked point: within ``wall_m`` it is a wall, within ``inflate_m`` it costs
    ``inflate_cost`` times its length, within ``margin_m`` beyond that ``margin_cost`` times. A
    command is then judged by the cost where it leads, so a robot before a parked car goes round
    it rather than turning back and forth in front of it (the navigation function of the global
    dynamic window approach), and a robot already too near something is led away from it. Cells
    farther than ``corridor_m`` from the polyline ``route`` cost ``off_route_cost`` times more, and
    with a ``side`` taken (1: left of the line to the goal, -1: right) the other side's cells
    ``other_side_cost`` times more. A goal beyond the window is taken where the ray to it leaves
    the window; a goal in a wall, at the nearest free cell."""

    _edges: ClassVar[dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def __init__(self, points: np.ndarray, goal: np.ndarray, radius_m: float, resolution_m: float,
                 inflate_m: float, margin_m: float = 0.0, wall_m: float = 0.3, inflate_cost: float = 12.0,
                 margin_cost: float = 4.0, route: np.ndarray | None = None, corridor_m: float = math.inf,
                 off_route_cost: float = 4.0, side: float = 0.0, other_side_cost: float = 2.0) -> None:
        n = max(3, int(round(2 * radius_m / resolution_m)))
        self.n, self.res, self.radius = n, resolution_m, n * resolution_m / 2
        seen = np.zeros((n, n), np.uint8)
        ij = self.cells(points)
        inside = ((ij >= 0) & (ij < n)).all(-1)
        seen[ij[inside, 0], ij[inside, 1]] = 1
        centres = (np.arange(n) + 0.5) * resolution_m - self.radius
        cx, cy = np.meshgrid(centres, centres, indexing="ij")
        self.blocked = _dilated(seen, wall_m / resolution_m).astype(bool)
        self.blocked[np.hypot(cx, cy) <= 0.25] = False  # where the robot stands is not a wall, whatever was seen
        weight = np.ones((n, n))
        if side != 0.0:
            # the way round on the other side of the line to the goal than the one taken costs more
            # (a robot that sees more of a car as it turns must not turn back and forth)
            g0 = np.asarray(goal, np.float64)
            weight[np.sign(g0[0] * cy - g0[1] * cx) == -np.sign(side)] *= other_side_cost
        if route is not None and len(route) and math.isfinite(corridor_m):
            # off the route's corridor (what the route's nodes say is where the data drove) costs more
            corridor = np.zeros((n, n), np.uint8)
            line = np.round(((np.asarray(route, np.float64).reshape(-1, 2) + self.radius) / resolution_m - 0.5)
                            * 16).astype(np.int32)[:, ::-1]  # (column, row), 4 fractional bits
            cv2.polylines(corridor, [line.reshape(-1, 1, 2)], False, 1, thickness=max(1, round(2 * corridor_m /
                          resolution_m)), lineType=cv2.LINE_8, shift=4)
            weight[corridor == 0] *= off_route_cost
        inflated = _dilated(seen, inflate_m / resolution_m).astype(bool)
        margin = _dilated(seen, (inflate_m + margin_m) / resolution_m).astype(bool) & ~inflated
        weight *= np.where(inflated, inflate_cost, np.where(margin, margin_cost, 1.0))
        g = np.asarray(goal, np.float64)
        reach = self.radius - resolution_m
        if float(np.abs(g).max()) > reach:
            g = g * reach / float(np.abs(g).max())  # where the ray to it leaves the window
        gi = np.clip(self.cells(g[None])[0], 0, n - 1)
        if self.blocked[gi[0], gi[1]]:
            free = np.argwhere(~self.blocked)
            if len(free) == 0:
                self.cost = np.full((n, n), np.inf)
                return
            gi = free[int(np.argmin(np.hypot(*(free - gi).T)))]
        src, dst, length = self._grid_edges(n)
        flat = self.blocked.ravel()
        keep = ~(flat[src] | flat[dst])
        length = length * weight.ravel()[dst]
        graph = csr_matrix((length[keep], (src[keep], dst[keep])), shape=(n * n, n * n))
        self.cost = dijkstra(graph, indices=int(gi[0] * n + gi[1])).reshape(n, n) * resolution_m

    def descend(self, length_m: float) -> np.ndarray | None:
        """The point (robot frame) ``length_m`` along the way down the field from the robot (to the
        lowest neighbour, cell after cell), or None where no way leads down to the goal."""
        n = self.n
        i, j = (int(v) for v in np.clip(self.cells(np.zeros((1, 2)))[0], 0, n - 1))
        if not math.isfinite(self.cost[i, j]):
            return None
        walked = 0.0
        while walked < length_m:
            best, step = self.cost[i, j], None
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    a, b = i + di, j + dj
                    if (di or dj) and 0 <= a < n and 0 <= b < n and self.cost[a, b] < best:
                        best, step = self.cost[a, b], (a, b)
            if step is None:  # the goal
                break
            walked += self.res * math.hypot(step[0] - i, step[1] - j)
            i, j = step
        return (np.array([i, j], np.float64) + 0.5) * self.res - self.radius

    def cells(self, xy: np.ndarray) -> np.ndarray:
        """``[N, 2]`` robot-frame points -> ``int [N, 2]`` (row, column) cells (may lie outside)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        return np.floor((xy + self.radius) / self.res).astype(np.int64)

    def at(self, xy: np.ndarray) -> np.ndarray:
        """``[..., 2]`` robot-frame points -> the cost to go there (inf in a wall or off the window)."""
        xy = np.asarray(xy, np.float64)
        ij = self.cells(xy.reshape(-1, 2))
        inside = ((ij >= 0) & (ij < self.n)).all(-1)
        out = np.full(len(ij), np.inf)
        out[inside] = self.cost[ij[inside, 0], ij[inside, 1]]
        return out.reshape(xy.shape[:-1])

    @classmethod
    def _grid_edges(cls, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cached = cls._edges.get(n)
        if cached is None:
            idx = np.arange(n * n).reshape(n, n)
            src, dst, length = [], [], []
            for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
                a = idx[max(0, -di):n - max(0, di), max(0, -dj):n - max(0, dj)]
                b = idx[max(0, di):n - max(0, -di) or None, max(0, dj):n - max(0, -dj) or None]
                a, b = a.ravel(), b.ravel()
                w = math.hypot(di, dj)
                src += [a, b]
                dst += [b, a]
                length += [np.full(len(a), w), np.full(len(a), w)]
            cached = (np.concatenate(src), np.concatenate(dst), np.concatenate(length))
            cls._edges[n] = cached
        return cached


def polyline_distance(xy: np.ndarray, line: np.ndarray) -> np.ndarray:
    """``[N, 2]`` points -> ``[N]``: the distance to the polyline through ``[K, 2]`` points."""
    line = np.asarray(line, np.float64).reshape(-1, 2)
    if len(line) == 1:
        return np.hypot(*(xy - line[0]).T)
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((xy[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12)[None], 0, 1)
    d = xy[:, None] - (a[None] + t[..., None] * ab[None])
    return np.sqrt((d * d).sum(-1)).min(-1)


def _dilated(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """``uint8`` mask grown by a disc of ``radius_cells`` (rounded up)."""
    k = int(math.ceil(radius_cells - 1e-9))
    if k <= 0:
        return mask
    return cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))


def unicycle(commands: np.ndarray, seconds: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Where constant commands ``[C, 2]`` (v, w) take the robot from the origin: ``[C, n, 2]``
    points over ``seconds`` and the heading at the end ``[C]`` (exact arcs of a unicycle)."""
    t = np.linspace(seconds / n, seconds, n)[None, :]
    v, w = commands[:, :1], commands[:, 1:]
    straight = np.abs(w) < 1e-6
    safe = np.where(straight, 1.0, w)
    x = np.where(straight, v * t, v / safe * np.sin(safe * t))
    y = np.where(straight, 0.0, v / safe * (1.0 - np.cos(safe * t)))
    return np.stack([x, y], -1), (w * seconds)[:, 0]


class ObstacleMemory:
    """Blocked ground points in the odometry frame, forgotten after ``frames`` frames."""

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self.points: list[tuple[int, np.ndarray]] = []

    def clear(self) -> None:
        self.points.clear()

    def update(self, t: int, points: np.ndarray, odom: Any | None, free: np.ndarray | None = None,
               free_cell_m: float = 0.25) -> np.ndarray:
        """Add this frame's points (robot frame); all remembered points, in the robot frame.
        ``free``: ground points (robot frame) this frame shows familiar: remembered points in their
        cells (``free_cell_m`` squares) are forgotten (a walker who left, a patch misjudged once)."""
        if odom is None:
            return points
        kept = [(when, p) for when, p in self.points if t - when <= self.frames]
        if free is not None and len(free) and kept:
            seen = _cell_keys(to_odom(free, odom), free_cell_m)
            kept = [(when, p[~np.isin(_cell_keys(p, free_cell_m), seen)]) for when, p in kept]
        self.points = [(when, p) for when, p in kept if len(p)] + [(t, to_odom(points, odom))]
        return to_robot(np.concatenate([p for _, p in self.points]), odom)


def _cell_keys(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """``[N, 2]`` points -> ``int64 [N]``: one key per ``cell_m`` square they fall in."""
    ij = np.floor(xy / cell_m).astype(np.int64)
    return ij[:, 0] * 1_000_003 + ij[:, 1]


def to_odom(xy: np.ndarray, odom: Any) -> np.ndarray:
    """``[N, 2]`` points in the robot's frame -> the odometry frame, the robot at pose ``odom``."""
    x, y, yaw = (float(v) for v in odom)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * xy[:, 0] - s * xy[:, 1], y + s * xy[:, 0] + c * xy[:, 1]], -1)


def to_robot(xy: np.ndarray, odom: Any) -> np.ndarray:
    """``[N, 2]`` points in the odometry frame -> the frame of the robot at pose ``odom``."""
    x, y, yaw = (float(v) for v in odom)
    c, s = math.cos(yaw), math.sin(yaw)
    d = xy - np.array([x, y])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)
