"""Procedural layouts of the three scenarios: paths, buildings and props as plain geometry.

A layout knows nothing of MuJoCo: the arena turns it into MJCF, the route planner into an
occupancy grid, the top-down view into a picture. Positions scale with ``scale``; the sizes of
things a robot meets at its own scale (path widths, benches, trees) do not, so a shrunk scenario
is still drivable. World frame: origin at the centre, x along the long side, z up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scaleframe_worlds.mujoco_scout.config import SCENARIOS

#: the paper's sizes (m), Table I
SIZES: dict[str, tuple[float, float]] = {
    "garden": (270.0, 50.0),
    "office_park": (150.0, 100.0),
    "plaza": (200.0, 150.0),
}
GRID_RES = 0.25  # m per occupancy cell
N_BUILDING_MATERIALS = 12
N_CROWN_MATERIALS = 4
#: saturated colours of the wayfinding markers; a marker shows two of them, one above the other
MARKER_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.85, 0.15, 0.12), (0.95, 0.75, 0.1), (0.15, 0.35, 0.85), (0.9, 0.45, 0.1),
    (0.6, 0.2, 0.7), (0.95, 0.95, 0.95), (0.1, 0.1, 0.12), (0.1, 0.7, 0.75))
MARKER_EVERY = 12.0  # m of path between two markers
MARKER_SIZE = (1.0, 4.0)  # width of the square column, height (m)


@dataclass(frozen=True)
class PathLine:
    """A drivable strip along a polyline: footpath, road or the bus loop."""

    points: tuple[tuple[float, float], ...]
    width: float
    kind: str = "path"  # path | road
    closed: bool = False


@dataclass(frozen=True)
class Block:
    """A box standing on the ground: building, hedge, bench, paved square, ... (full sizes)."""

    x: float
    y: float
    sx: float
    sy: float
    sz: float
    yaw: float = 0.0
    material: int = 0

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [self.sx / 2, self.sy / 2]
        return local @ np.array([[c, s], [-s, c]]) + [self.x, self.y]


@dataclass(frozen=True)
class Tree:
    x: float
    y: float
    height: float
    crown: float  # crown radius
    material: int = 0
    trunk: float = 0.15  # trunk radius


@dataclass(frozen=True)
class Marker:
    """A wayfinding column beside a path: a lower and an upper colour (indices of MARKER_COLOURS).

    Gardens and parks look alike from place to place (grass, trees, paving); the markers give
    every stretch of path something of its own, as signs, sculptures and kiosks do in real parks."""

    x: float
    y: float
    lower: int
    upper: int


@dataclass
class Layout:
    """Everything placed in one scenario."""

    scenario: str
    size: tuple[float, float]
    seed: int
    scale: float
    paths: list[PathLine] = field(default_factory=list)
    squares: list[Block] = field(default_factory=list)  # paved open areas, drivable
    buildings: list[Block] = field(default_factory=list)
    hedges: list[Block] = field(default_factory=list)
    benches: list[Block] = field(default_factory=list)
    fountains: list[tuple[float, float, float]] = field(default_factory=list)  # x, y, radius
    trees: list[Tree] = field(default_factory=list)
    lamps: list[tuple[float, float]] = field(default_factory=list)
    markers: list[Marker] = field(default_factory=list)
    bus_loop: np.ndarray | None = None  # [N, 2] closed polyline
    walker_routes: list[np.ndarray] = field(default_factory=list)  # [N, 2] each, walked back and forth

    # -- rasters on the occupancy grid (row = y, column = x, origin at the lower-left corner) --

    @property
    def grid_shape(self) -> tuple[int, int]:
        w, h = self.size
        return int(math.ceil(h / GRID_RES)), int(math.ceil(w / GRID_RES))

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) -> fractional (column, row) of the grid."""
        w, h = self.size
        return (np.asarray(xy, dtype=np.float64) + [w / 2, h / 2]) / GRID_RES

    def paved_mask(self) -> np.ndarray:
        """``uint8 [rows, cols]``, 1 where the ground is path, road or paved square."""
        mask = np.zeros(self.grid_shape, np.uint8)
        for path in self.paths:
            pts = np.round(self.to_cell(path.points) * 16).astype(np.int32)
            cv2.polylines(mask, [pts], path.closed, 1, max(1, round(path.width / GRID_RES)),
                          cv2.LINE_8, shift=4)
        for square in self.squares:
            _fill(mask, self.to_cell(square.corners()))
        return mask

    def obstacle_mask(self) -> np.ndarray:
        """``uint8 [rows, cols]``, 1 where something stands that the chassis would hit."""
        mask = np.zeros(self.grid_shape, np.uint8)
        for block in self.buildings + self.hedges + self.benches:
            _fill(mask, self.to_cell(block.corners()))
        for x, y, r in self.fountains:
            _disc(mask, self.to_cell((x, y)), r / GRID_RES)
        for t in self.trees:
            _disc(mask, self.to_cell((t.x, t.y)), t.trunk / GRID_RES)
        for x, y in self.lamps:
            _disc(mask, self.to_cell((x, y)), 0.1 / GRID_RES)
        for m in self.markers:
            _disc(mask, self.to_cell((m.x, m.y)), MARKER_SIZE[0] * 0.71 / GRID_RES)
        mask[0, :] = mask[-1, :] = mask[:, 0] = mask[:, -1] = 1  # the boundary fence
        return mask

    def geom_count(self) -> int:
        """Scenery geoms the arena will build: keeps rendering cost visible."""
        return (len(self.paths) * 8 + len(self.squares) + 2 * len(self.buildings)
                + len(self.hedges) + 2 * len(self.benches) + len(self.fountains)
                + 2 * len(self.trees) + 2 * len(self.lamps) + len(self.markers))


def _fill(mask: np.ndarray, cells: np.ndarray) -> None:
    cv2.fillPoly(mask, [np.round(cells * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)


def _disc(mask: np.ndarray, cell: np.ndarray, radius: float) -> None:
    centre = tuple(int(v) for v in np.round(np.asarray(cell) * 16))
    cv2.circle(mask, centre, max(16, round(radius * 16)), 1, -1, cv2.LINE_8, shift=4)


# ------------------------------------------------------------------------------------------------
# Generation
# ------------------------------------------------------------------------------------------------


def make_layout(scenario: str, scale: float = 1.0, seed: int = 0) -> Layout:
    """The layout of ``scenario`` at ``scale`` for ``seed``; the same arguments, the same layout."""
    if scenario not in SIZES:
        raise ValueError(f"unknown scenario {scenario!r}; use one of {', '.join(SCENARIOS)}")
    w, h = SIZES[scenario]
    layout = Layout(scenario, (w * scale, h * scale), seed, scale)
    rng = np.random.default_rng([seed, SCENARIOS.index(scenario)])
    {"garden": _garden, "office_park": _office_park, "plaza": _plaza}[scenario](layout, rng)
    _dress(layout, rng)
    return layout


def _garden(lay: Layout, rng: np.random.Generator) -> None:
    w, h = lay.size
    width = min(3.0, h / 6)
    n = max(6, int(w / 10))
    xs = np.linspace(-w / 2 + 3, w / 2 - 3, n)
    phase = rng.uniform(0, 2 * np.pi, 2)
    amp = 0.22 * h
    ys = amp * (0.7 * np.sin(2 * np.pi * xs / (w / 2.3) + phase[0])
                + 0.3 * np.sin(2 * np.pi * xs / (w / 5.7) + phase[1]))
    main = np.stack([xs, ys], 1)
    lay.paths.append(_line(main, width))
    # side loops: leave the main path, run along the far edge of the park, come back
    n_loops = max(1, round(3 * lay.scale))
    starts = np.sort(rng.choice(np.arange(1, n - 2), size=min(n_loops, n - 3), replace=False))
    for i0 in starts:
        i1 = min(i0 + int(rng.integers(2, 4)), n - 1)
        side = -np.sign(main[i0:i1 + 1, 1].mean()) or 1.0
        edge = side * (h / 2 - max(3.0, 0.12 * h))
        mid = [(x, edge) for x in np.linspace(main[i0, 0], main[i1, 0], i1 - i0 + 1)[1:-1]]
        if not mid:
            mid = [((main[i0, 0] + main[i1, 0]) / 2, edge)]
        lay.paths.append(_line([tuple(main[i0]), *mid, tuple(main[i1])], width * 0.85))
    _scatter_blocks(lay, rng, lay.buildings, max(1, round(6 * lay.scale)),
                    (6, 14), (3, 6), margin=2.0)


def _office_park(lay: Layout, rng: np.random.Generator) -> None:
    w, h = lay.size
    inset = max(3.0, 6 * lay.scale)
    road = min(6.0, h / 6)
    ring = [(-w / 2 + inset, -h / 2 + inset), (w / 2 - inset, -h / 2 + inset),
            (w / 2 - inset, h / 2 - inset), (-w / 2 + inset, h / 2 - inset)]
    lay.paths.append(PathLine(tuple(ring), road, "road", closed=True))
    lay.bus_loop = np.array(ring)
    cx = rng.uniform(-0.15, 0.15) * w
    cy = rng.uniform(-0.1, 0.1) * h
    street = min(5.0, road * 0.8)
    lay.paths.append(_line([(cx, ring[0][1]), (cx, ring[2][1])], street, "road"))
    lay.paths.append(_line([(ring[0][0], cy), (ring[1][0], cy)], street, "road"))
    # one office building per block, or two with a footpath between them
    x_edges = [ring[0][0] + road / 2, cx - street / 2, cx + street / 2, ring[1][0] - road / 2]
    y_edges = [ring[0][1] + road / 2, cy - street / 2, cy + street / 2, ring[2][1] - road / 2]
    gap = max(1.0, 7 * lay.scale)
    for x0, x1 in ((x_edges[0], x_edges[1]), (x_edges[2], x_edges[3])):
        for y0, y1 in ((y_edges[0], y_edges[1]), (y_edges[2], y_edges[3])):
            bx0, bx1, by0, by1 = x0 + gap, x1 - gap, y0 + gap, y1 - gap
            if bx1 - bx0 < 2 or by1 - by0 < 2:
                continue
            if rng.random() < 0.6 and bx1 - bx0 > 14:
                split = rng.uniform(0.4, 0.6) * (bx1 - bx0) + bx0
                lay.paths.append(_line([(split, y0), (split, y1)], 2.5))
                parts = [(bx0, split - 3.0), (split + 3.0, bx1)]
            else:
                parts = [(bx0, bx1)]
            for px0, px1 in parts:
                if px1 - px0 < 2:
                    continue
                lay.buildings.append(Block((px0 + px1) / 2, (by0 + by1) / 2, px1 - px0, by1 - by0,
                                           rng.uniform(8, 25) * max(lay.scale, 0.3),
                                           material=int(rng.integers(N_BUILDING_MATERIALS))))


def _plaza(lay: Layout, rng: np.random.Generator) -> None:
    w, h = lay.size
    sq_w, sq_h = 0.3 * w * rng.uniform(0.9, 1.1), 0.3 * h * rng.uniform(0.9, 1.1)
    lay.squares.append(Block(0.0, 0.0, sq_w, sq_h, 0.0))
    lay.fountains.append((0.0, 0.0, max(1.0, 3.0 * lay.scale)))
    road = min(6.0, h / 6)
    rx, ry = sq_w / 2 + max(road, 0.12 * w), sq_h / 2 + max(road, 0.12 * h)
    ring = [(-rx, -ry), (rx, -ry), (rx, ry), (-rx, ry)]
    lay.paths.append(PathLine(tuple(ring), road, "road", closed=True))
    lay.bus_loop = np.array(ring)
    # radial paths from the square out to the edges and corners of the plaza
    path_w = min(4.0, h / 8)
    for ang in np.arange(8) * np.pi / 4 + rng.uniform(-0.1, 0.1):
        d = np.array([math.cos(ang), math.sin(ang)])
        inner = d * min(sq_w / 2 / max(abs(d[0]), 1e-6), sq_h / 2 / max(abs(d[1]), 1e-6)) * 0.95
        reach = min((w / 2 - 2) / max(abs(d[0]), 1e-6), (h / 2 - 2) / max(abs(d[1]), 1e-6))
        lay.paths.append(_line([tuple(inner), tuple(d * reach)], path_w))
    _scatter_blocks(lay, rng, lay.buildings, max(2, round(12 * lay.scale**2 * 4)),
                    (12, 35), (6, 30), margin=3.0)


def _line(points, width: float, kind: str = "path") -> PathLine:
    return PathLine(tuple((float(x), float(y)) for x, y in points), float(width), kind)


def _free_mask(lay: Layout, clearance: float) -> np.ndarray:
    """Cells where nothing is built yet and no path runs within ``clearance`` m."""
    taken = lay.paved_mask() | lay.obstacle_mask()
    k = max(1, int(round(clearance / GRID_RES)))
    return cv2.dilate(taken, np.ones((2 * k + 1, 2 * k + 1), np.uint8)) == 0


def _fits(lay: Layout, free: np.ndarray, corners: np.ndarray) -> bool:
    one = np.zeros(free.shape, np.uint8)
    _fill(one, lay.to_cell(corners))
    inside = one.astype(bool)
    return bool(inside.any()) and bool(free[inside].all())


def _scatter_blocks(lay: Layout, rng: np.random.Generator, out: list[Block], count: int,
                    footprint: tuple[float, float], height: tuple[float, float], margin: float
                    ) -> None:
    w, h = lay.size
    s = max(lay.scale, 0.2)
    margin *= min(1.0, 2 * lay.scale)  # a shrunk scenario keeps a few buildings
    free = _free_mask(lay, margin)
    for _ in range(count * 30):
        if count <= 0:
            break
        sx, sy = rng.uniform(*footprint, 2) * s
        block = Block(rng.uniform(-w / 2, w / 2), rng.uniform(-h / 2, h / 2), sx, sy,
                      rng.uniform(*height) * s, float(rng.choice([0.0, np.pi / 2])),
                      int(rng.integers(N_BUILDING_MATERIALS)))
        if _fits(lay, free, block.corners()):
            out.append(block)
            _fill_false(lay, free, block, margin)
            count -= 1


def _fill_false(lay: Layout, free: np.ndarray, block: Block, margin: float) -> None:
    grown = Block(block.x, block.y, block.sx + 2 * margin, block.sy + 2 * margin, block.sz,
                  block.yaw)
    one = np.zeros(free.shape, np.uint8)
    _fill(one, lay.to_cell(grown.corners()))
    free[one.astype(bool)] = False


def _segments(lay: Layout) -> list[tuple[np.ndarray, np.ndarray, float]]:
    out = []
    for path in lay.paths:
        pts = np.array(path.points)
        if path.closed:
            pts = np.vstack([pts, pts[:1]])
        out += [(pts[i], pts[i + 1], path.width) for i in range(len(pts) - 1)]
    return out


def _dress(lay: Layout, rng: np.random.Generator) -> None:
    """Lamps, benches, hedges beside the paths; trees and pedestrians' walks everywhere."""
    w, h = lay.size
    paved = lay.paved_mask().astype(bool)
    lamp_every, bench_p, hedge_p = 18.0, 0.35, 0.45
    for a, b, width in _segments(lay):
        seg = b - a
        length = float(np.linalg.norm(seg))
        if length < 1.0:
            continue
        t_hat = seg / length
        n_hat = np.array([-t_hat[1], t_hat[0]])
        yaw = math.atan2(t_hat[1], t_hat[0])
        for k, t in enumerate(np.arange(lamp_every / 2, length, lamp_every)):
            side = 1 if k % 2 == 0 else -1
            xy = a + t_hat * t + n_hat * side * (width / 2 + 0.7)
            lay.lamps.append((float(xy[0]), float(xy[1])))
        if length > 6 and rng.random() < bench_p:
            t = rng.uniform(0.2, 0.8) * length
            side = rng.choice([-1, 1])
            xy = a + t_hat * t + n_hat * side * (width / 2 + 0.9)
            lay.benches.append(Block(float(xy[0]), float(xy[1]), 1.8, 0.6, 0.9, yaw,
                                     int(rng.integers(3))))
        if length > 8 and rng.random() < hedge_p:
            side = rng.choice([-1, 1])
            hl = rng.uniform(0.3, 0.6) * length
            t = rng.uniform(hl / 2, length - hl / 2)
            xy = a + t_hat * t + n_hat * side * (width / 2 + 1.8)
            lay.hedges.append(Block(float(xy[0]), float(xy[1]), hl, 0.8,
                                    float(rng.uniform(0.8, 1.5)), yaw, int(rng.integers(2))))
    # nothing beside one path may stand on another
    lay.lamps = [p for p in lay.lamps if _clear_disc(lay, paved, p, 0.4)]
    lay.benches = [b for b in lay.benches if _clear_block(lay, paved, b)]
    lay.hedges = [b for b in lay.hedges if _clear_block(lay, paved, b)]
    _place_markers(lay, rng, paved)
    # trees: about one per 90 m^2 of open ground, never on pavement or in buildings
    free = _free_mask(lay, 1.5)
    area = w * h
    target = int(area / 90 * (0.6 if lay.scenario != "garden" else 1.0))
    for _ in range(target * 4):
        if len(lay.trees) >= target:
            break
        x, y = rng.uniform(-w / 2 + 1, w / 2 - 1), rng.uniform(-h / 2 + 1, h / 2 - 1)
        c = lay.to_cell((x, y)).astype(int)
        if not free[min(c[1], free.shape[0] - 1), min(c[0], free.shape[1] - 1)]:
            continue
        lay.trees.append(Tree(float(x), float(y), float(rng.uniform(3, 8)),
                              float(rng.uniform(1.2, 2.5)), int(rng.integers(N_CROWN_MATERIALS))))
        k = int(2.5 / GRID_RES)
        free[max(0, c[1] - k):c[1] + k, max(0, c[0] - k):c[0] + k] = False
    # pedestrians walk back and forth along a stretch of a path (office_park and plaza only)
    if lay.scenario != "garden":
        walks = [p for p in lay.paths if p.kind == "path"] or lay.paths
        for i in range(16):
            path = walks[i % len(walks)]
            pts = np.array(path.points)
            offset = rng.uniform(-0.3, 0.3) * path.width
            seg = pts[-1] - pts[0]
            normal = np.array([-seg[1], seg[0]]) / max(float(np.linalg.norm(seg)), 1e-9)
            lay.walker_routes.append(pts + normal * offset)


def _place_markers(lay: Layout, rng: np.random.Generator, paved: np.ndarray) -> None:
    """A marker every MARKER_EVERY m along each path, sides alternating, never two alike in a row:
    the colour pairs are dealt from a shuffled deck of all ordered pairs of distinct colours."""
    n = len(MARKER_COLOURS)
    deck = [(a, b) for a in range(n) for b in range(n) if a != b]
    order = rng.permutation(len(deck))
    taken = lay.obstacle_mask().astype(bool)
    k = 0
    for a, b, width in _segments(lay):
        seg = b - a
        length = float(np.linalg.norm(seg))
        if length < MARKER_EVERY / 2:
            continue
        t_hat = seg / length
        n_hat = np.array([-t_hat[1], t_hat[0]])
        for t in np.arange(rng.uniform(0.3, 0.7) * MARKER_EVERY, length, MARKER_EVERY):
            side = 1 if k % 2 == 0 else -1
            xy = a + t_hat * t + n_hat * side * (width / 2 + 1.6)
            r = MARKER_SIZE[0] * 0.71
            if not _clear_disc(lay, paved, (float(xy[0]), float(xy[1])), r + 0.3):
                continue
            cell = lay.to_cell(xy).astype(int)
            rows, cols = taken.shape
            if not (0 <= cell[1] < rows and 0 <= cell[0] < cols) or taken[cell[1], cell[0]]:
                continue
            lower, upper = deck[order[k % len(deck)]]
            lay.markers.append(Marker(float(xy[0]), float(xy[1]), lower, upper))
            k += 1


def _clear_disc(lay: Layout, paved: np.ndarray, xy: tuple[float, float], r: float) -> bool:
    one = np.zeros(paved.shape, np.uint8)
    _disc(one, lay.to_cell(xy), r / GRID_RES)
    return not paved[one.astype(bool)].any()


def _clear_block(lay: Layout, paved: np.ndarray, block: Block) -> bool:
    one = np.zeros(paved.shape, np.uint8)
    _fill(one, lay.to_cell(block.corners()))
    inside = one.astype(bool)
    w, h = lay.size
    in_bounds = np.all(np.abs(block.corners()) < [w / 2 - 0.5, h / 2 - 0.5])
    return bool(in_bounds) and not paved[inside].any()
