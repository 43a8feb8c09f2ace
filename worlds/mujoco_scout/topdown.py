"""A top-down picture of a layout, drawn with OpenCV, and trajectories drawn on it.

Images are BGR (OpenCV's order) with +y up: row 0 is the scenario's north edge.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import cv2
import numpy as np
from scaleframe_worlds.mujoco_scout.layout import MARKER_COLOURS, MARKER_SIZE, N_BUILDING_MATERIALS, Block, Layout

Color = tuple[int, int, int]  # BGR
GRASS: Color = (70, 140, 85)
PATH: Color = (160, 170, 175)
ROAD: Color = (70, 65, 65)
SQUARE: Color = (175, 185, 190)
TREE: Color = (40, 95, 40)
HEDGE: Color = (30, 80, 30)
BENCH: Color = (40, 75, 120)
LAMP: Color = (120, 230, 250)
BUS: Color = (0, 200, 255)
PATH_EDGE: Color = (90, 95, 100)
CENTRE_LINE: Color = (250, 250, 250)


def _building_color(i: int) -> Color:
    hue = int(180 * i / N_BUILDING_MATERIALS)
    hsv = np.uint8([[[hue, 120, 200]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0])


class TopDownMap:
    """The layout rendered once; ``image()`` returns a copy to draw trajectories on."""

    def __init__(self, layout: Layout, px_per_m: float | None = None) -> None:
        self.layout = layout
        w, h = layout.size
        # about 1200 px along the long side unless asked otherwise
        self.px_per_m = px_per_m or max(2.0, 1200.0 / max(w, h))
        self.shape = (int(math.ceil(h * self.px_per_m)), int(math.ceil(w * self.px_per_m)))
        self._base = self._draw()

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) ``[..., 2]`` -> pixel (column, row), fixed point with 4 fraction bits."""
        w, h = self.layout.size
        xy = np.asarray(xy, dtype=np.float64)
        col = (xy[..., 0] + w / 2) * self.px_per_m
        row = (h / 2 - xy[..., 1]) * self.px_per_m
        return np.round(np.stack([col, row], -1) * 16).astype(np.int32)

    def image(self) -> np.ndarray:
        return self._base.copy()

    def _poly(self, img: np.ndarray, corners: np.ndarray, color: Color) -> None:
        cv2.fillPoly(img, [self.to_px(corners)], color, cv2.LINE_AA, shift=4)

    def _draw(self) -> np.ndarray:
        lay, s = self.layout, self.px_per_m
        img = np.full((*self.shape, 3), GRASS, np.uint8)
        # tree crowns first: from above they would hide the paths, which matter more on a map
        for t in lay.trees:
            cv2.circle(img, tuple(self.to_px((t.x, t.y))), max(16, round(t.crown * s * 16)), TREE,
                       -1, cv2.LINE_AA, shift=4)
        for sq in lay.squares:
            self._poly(img, sq.corners(), SQUARE)
        for path in lay.paths:  # a dark edge, then the surface
            width = max(1, round(path.width * s))
            cv2.polylines(img, [self.to_px(path.points)], path.closed, PATH_EDGE, width + 2, cv2.LINE_AA, shift=4)
        for path in lay.paths:
            cv2.polylines(img, [self.to_px(path.points)], path.closed,
                          ROAD if path.kind == "road" else PATH, max(1, round(path.width * s)),
                          cv2.LINE_AA, shift=4)
        for x, y, r in lay.fountains:
            cv2.circle(img, tuple(self.to_px((x, y))), round(r * s * 16), (180, 130, 80), -1,
                       cv2.LINE_AA, shift=4)
        for b in lay.hedges:
            self._poly(img, b.corners(), HEDGE)
        for b in lay.benches:
            self._poly(img, b.corners(), BENCH)
        for b in lay.buildings:
            self._poly(img, b.corners(), _building_color(b.material))
            cv2.polylines(img, [self.to_px(b.corners())], True, (40, 40, 40), 1, cv2.LINE_AA,
                          shift=4)
        for x, y in lay.lamps:
            cv2.circle(img, tuple(self.to_px((x, y))), max(16, round(0.4 * s * 16)), LAMP, -1,
                       cv2.LINE_AA, shift=4)
        for m in lay.markers:
            bgr = tuple(int(255 * c) for c in MARKER_COLOURS[m.upper][::-1])
            self._poly(img, Block(m.x, m.y, MARKER_SIZE[0] * 1.5, MARKER_SIZE[0] * 1.5, 0.0).corners(), bgr)
        # the network the routes follow, as centre lines over everything but the bus on its loop
        for path in lay.paths:
            cv2.polylines(img, [self.to_px(path.points)], path.closed, CENTRE_LINE, 1, cv2.LINE_AA, shift=4)
        if lay.bus_loop is not None:
            cv2.polylines(img, [self.to_px(lay.bus_loop)], True, BUS, 1, cv2.LINE_AA, shift=4)
        return img

    # -- drawing on a copy ---------------------------------------------------------------------

    def draw_trajectory(self, img: np.ndarray, poses: Sequence[Sequence[float]],
                        color: Color = (0, 0, 255), thickness: int = 2) -> np.ndarray:
        """Draw a driven path (poses (x, y[, yaw])) in place and return ``img``."""
        pts = np.asarray([p[:2] for p in poses], dtype=np.float64)
        if len(pts) >= 2:
            cv2.polylines(img, [self.to_px(pts)], False, color, thickness, cv2.LINE_AA, shift=4)
        if len(pts):
            self.draw_pose(img, poses[-1], color)
        return img

    def draw_pose(self, img: np.ndarray, pose: Sequence[float], color: Color = (0, 0, 255),
                  length: float = 3.0) -> np.ndarray:
        """A dot with a heading tick at ``pose``."""
        x, y = pose[0], pose[1]
        yaw = pose[2] if len(pose) > 2 else 0.0
        tip = (x + length * math.cos(yaw), y + length * math.sin(yaw))
        px = tuple(self.to_px((x, y)))
        cv2.circle(img, px, 4 * 16, color, -1, cv2.LINE_AA, shift=4)
        cv2.line(img, px, tuple(self.to_px(tip)), color, 2, cv2.LINE_AA, shift=4)
        return img

    def draw_obstacles(self, img: np.ndarray, footprints: Iterable[Block],
                       color: Color = (0, 0, 200)) -> np.ndarray:
        for b in footprints:
            self._poly(img, b.corners(), color)
        return img


def draw_trajectories(layout: Layout, trajectories: Sequence[Sequence[Sequence[float]]],
                      colors: Sequence[Color] | None = None, px_per_m: float | None = None
                      ) -> np.ndarray:
    """The top-down map with each trajectory (a list of poses) in its colour."""
    view = TopDownMap(layout, px_per_m)
    img = view.image()
    palette = colors or [(0, 0, 255), (255, 0, 0), (0, 255, 255), (255, 0, 255)]
    for i, poses in enumerate(trajectories):
        view.draw_trajectory(img, poses, palette[i % len(palette)])
    return img


# -- the framed figure: axes in metres, scale bar, legend, trials ----------------------------------

FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.4
LINE_H = 18  # px per text row of the margins
INK: Color = (30, 30, 30)
PAPER: Color = (255, 255, 255)
START: Color = (0, 230, 0)  # a trial's start: a green dot with a heading tick
GOAL: Color = (0, 0, 255)  # a trial's goal: a red diamond
TICK_PX = 5
MIN_TICK_GAP_PX = 55  # tick labels at least this far apart

#: one trial to draw: its label, start (x, y[, yaw]) and goal (x, y[, yaw]) in world metres
TrialMark = tuple[str, Sequence[float], Sequence[float]]


def nice_length(at_least: float) -> float:
    """The smallest 1, 2 or 5 times a power of ten that is at least ``at_least`` (> 0)."""
    k = math.floor(math.log10(at_least))
    for base in (1.0, 2.0, 5.0, 10.0):
        if base * 10.0**k >= at_least * (1 - 1e-9):
            return base * 10.0**k
    return 10.0 ** (k + 1)


def ticks(half: float, step: float) -> list[float]:
    """Multiples of ``step`` in [-half, half] (0 always among them)."""
    n = math.floor(half / step + 1e-9)
    return [i * step for i in range(-n, n + 1)]


def _label(value: float) -> str:
    return f"{value:g}" if abs(value) > 1e-9 else "0"


def _text_w(text: str) -> int:
    return cv2.getTextSize(text, FONT, FONT_SCALE, 1)[0][0]


#: the legend's swatch of the wayfinding markers: one box of this width per marker colour
MARKER_SWATCH_PX = 8


def _swatch_w(kind: str) -> int:
    """Pixels from a legend entry's left edge to its text."""
    return 2 + MARKER_SWATCH_PX * len(MARKER_COLOURS) + 6 if kind == "markers" else 22


def _text(img: np.ndarray, text: str, org: tuple[int, int], halo: bool = False) -> None:
    if halo:  # readable on any background
        cv2.putText(img, text, org, FONT, FONT_SCALE, PAPER, 3, cv2.LINE_AA)
    cv2.putText(img, text, org, FONT, FONT_SCALE, INK, 1, cv2.LINE_AA)


class TopDownFigure:
    """The map framed for reading positions off it (``scaleframe world show``).

    Ticks on the four borders, labelled in metres on the left and bottom, in the world frame
    (origin at the centre of the layout, x to the right, y up), a faint grid at the ticks, a scale
    bar, a legend, and optionally trials' starts and goals with their labels. ``origin`` is the
    figure pixel (column, row) of the map's top-left corner, so world (x, y) lies at column
    ``origin[0] + (x + w / 2) * px_per_m`` and row ``origin[1] + (h / 2 - y) * px_per_m``.
    """

    def __init__(self, view: TopDownMap, title: str = "") -> None:
        self.view, self.title = view, title
        w, h = view.layout.size
        self.step = nice_length(MIN_TICK_GAP_PX / view.px_per_m)
        self.x_ticks, self.y_ticks = ticks(w / 2, self.step), ticks(h / 2, self.step)
        widest = max([_text_w(_label(v)) for v in self.y_ticks] + [_text_w("y (m)") - 6])
        self.origin = (TICK_PX + widest + 10, 2 * LINE_H + 6)
        self.right = max(14, _text_w(_label(self.x_ticks[-1])) // 2 + 6)

    @property
    def px_per_m(self) -> float:
        return self.view.px_per_m

    def pixel(self, xy: Sequence[float]) -> tuple[int, int]:
        """World (x, y) -> the figure's (column, row), rounded."""
        fx, fy = self.view.to_px(np.asarray(xy[:2], np.float64)) / 16.0
        return round(fx + self.origin[0]), round(fy + self.origin[1])

    def _fixed(self, xy: Sequence[float]) -> tuple[int, int]:
        c, r = self.view.to_px(np.asarray(xy[:2], np.float64))
        return int(c) + 16 * self.origin[0], int(r) + 16 * self.origin[1]

    def inside(self, xy: Sequence[float]) -> bool:
        w, h = self.view.layout.size
        return abs(float(xy[0])) <= w / 2 and abs(float(xy[1])) <= h / 2

    def image(self, trials: Sequence[TrialMark] = ()) -> np.ndarray:
        """``uint8 [H, W, 3]`` BGR: the framed map, with ``trials`` drawn when given."""
        base = self.view.image()
        self._grid(base)
        mh, mw = base.shape[:2]
        x0, y0 = self.origin
        width = x0 + mw + self.right
        entries = self._legend_entries(bool(trials))
        rows = self._legend_rows(entries, width)
        legend_top = y0 + mh + TICK_PX + 2 * LINE_H + 6
        canvas = np.full((legend_top + LINE_H * len(rows) + 6, width, 3), PAPER, np.uint8)
        canvas[y0:y0 + mh, x0:x0 + mw] = base
        cv2.rectangle(canvas, (x0 - 1, y0 - 1), (x0 + mw, y0 + mh), INK, 1)
        self._axes(canvas, mw, mh)
        self._scale_bar(canvas, mw)
        title = self.title if _text_w(self.title) <= width - 12 else self.title.split(":")[0]
        _text(canvas, title, (6, LINE_H - 4))
        if trials:
            self._trials(canvas, trials)
        self._legend(canvas, rows, legend_top)
        return canvas

    # -- parts ---------------------------------------------------------------------------------------

    def _grid(self, img: np.ndarray) -> None:
        """Faint lines at the ticks, the axes through the origin a little stronger."""
        w, h = self.view.layout.size
        lines = img.copy()
        for x in self.x_ticks:
            cv2.line(lines, tuple(self.view.to_px((x, -h / 2))), tuple(self.view.to_px((x, h / 2))),
                     PAPER, 1, cv2.LINE_8, shift=4)
        for y in self.y_ticks:
            cv2.line(lines, tuple(self.view.to_px((-w / 2, y))), tuple(self.view.to_px((w / 2, y))),
                     PAPER, 1, cv2.LINE_8, shift=4)
        cv2.addWeighted(lines, 0.3, img, 0.7, 0, dst=img)
        axes = img.copy()
        cv2.line(axes, tuple(self.view.to_px((0, -h / 2))), tuple(self.view.to_px((0, h / 2))), PAPER, 1,
                 cv2.LINE_8, shift=4)
        cv2.line(axes, tuple(self.view.to_px((-w / 2, 0))), tuple(self.view.to_px((w / 2, 0))), PAPER, 1,
                 cv2.LINE_8, shift=4)
        cv2.addWeighted(axes, 0.3, img, 0.7, 0, dst=img)

    def _axes(self, canvas: np.ndarray, mw: int, mh: int) -> None:
        x0, y0 = self.origin
        for x in self.x_ticks:
            c = self.pixel((x, 0.0))[0]
            cv2.line(canvas, (c, y0 - 1), (c, y0 - 1 - TICK_PX), INK, 1)
            cv2.line(canvas, (c, y0 + mh), (c, y0 + mh + TICK_PX), INK, 1)
            text = _label(x)
            _text(canvas, text, (c - _text_w(text) // 2, y0 + mh + TICK_PX + LINE_H - 4))
        for y in self.y_ticks:
            r = self.pixel((0.0, y))[1]
            cv2.line(canvas, (x0 - 1, r), (x0 - 1 - TICK_PX, r), INK, 1)
            cv2.line(canvas, (x0 + mw, r), (x0 + mw + TICK_PX, r), INK, 1)
            text = _label(y)
            _text(canvas, text, (x0 - TICK_PX - 4 - _text_w(text), r + 4))
        _text(canvas, "y (m)", (4, y0 - 9))
        _text(canvas, "x (m)", (x0 + mw // 2 - _text_w("x (m)") // 2, y0 + mh + TICK_PX + 2 * LINE_H - 6))

    def _scale_bar(self, canvas: np.ndarray, mw: int) -> None:
        """A bar of a round length, black and white halves, at the top right above the map."""
        w = self.view.layout.size[0]
        length = nice_length(w / 8)
        px = round(length * self.px_per_m)
        right = self.origin[0] + mw
        top = self.origin[1] - 13
        cv2.rectangle(canvas, (right - px, top), (right - 1, top + 5), INK, -1)
        cv2.rectangle(canvas, (right - px + px // 2, top + 1), (right - 2, top + 4), PAPER, -1)
        text = f"{_label(length)} m"
        _text(canvas, text, (right - px - 6 - _text_w(text), top + 7))

    def _trials(self, canvas: np.ndarray, trials: Sequence[TrialMark]) -> None:
        labels = []
        for label, start, goal in trials:
            gc, gr = self._fixed(goal)
            diamond = np.array([[gc, gr - 6 * 16], [gc + 6 * 16, gr], [gc, gr + 6 * 16], [gc - 6 * 16, gr]], np.int32)
            cv2.fillPoly(canvas, [diamond], GOAL, cv2.LINE_AA, shift=4)
            cv2.polylines(canvas, [diamond], True, INK, 1, cv2.LINE_AA, shift=4)
            sc, sr = self._fixed(start)
            cv2.circle(canvas, (sc, sr), 5 * 16, START, -1, cv2.LINE_AA, shift=4)
            cv2.circle(canvas, (sc, sr), 5 * 16, INK, 1, cv2.LINE_AA, shift=4)
            if len(start) > 2:  # the heading: a tick from the dot's edge outward
                d = np.array([math.cos(start[2]), -math.sin(start[2])]) * 16
                a, b = np.round([sc, sr] + 5 * d).astype(int), np.round([sc, sr] + 11 * d).astype(int)
                cv2.line(canvas, tuple(int(v) for v in a), tuple(int(v) for v in b), INK, 2, cv2.LINE_AA, shift=4)
            labels += [(label, self.pixel(start)), (label, self.pixel(goal))]
        for label, (c, r) in labels:  # over all markers, so none hides a label
            _text(canvas, label, (c + 7, r - 5), halo=True)

    def _legend_entries(self, with_trials: bool) -> list[tuple[str, str, Color]]:
        lay = self.view.layout
        entries: list[tuple[str, str, Color]] = []
        if any(p.kind == "path" for p in lay.paths):
            entries.append(("line", "path", PATH))
        if any(p.kind == "road" for p in lay.paths):
            entries.append(("line", "road", ROAD))
        if lay.squares:
            entries.append(("box", "paved square", SQUARE))
        entries.append(("centre", "route network", CENTRE_LINE))
        present = [(lay.buildings, "box", "building", _building_color(0)), (lay.trees, "dot", "tree", TREE),
                   (lay.hedges, "box", "hedge", HEDGE), (lay.benches, "box", "bench", BENCH),
                   (lay.lamps, "dot", "lamp", LAMP),
                   (lay.markers, "markers", f"wayfinding marker (upper colour, one of {len(MARKER_COLOURS)})", INK),
                   (lay.fountains, "dot", "fountain", (180, 130, 80))]
        entries += [(kind, name, colour) for items, kind, name, colour in present if items]
        if lay.bus_loop is not None:
            entries.append(("thin", "bus loop", BUS))
        if with_trials:
            entries += [("start", "trial start", START), ("goal", "trial goal (e3: easy/03)", GOAL)]
        return entries

    @staticmethod
    def _legend_rows(entries: list[tuple[str, str, Color]], width: int) -> list[list[tuple[str, str, Color]]]:
        rows: list[list[tuple[str, str, Color]]] = [[]]
        used = 6
        for entry in entries:
            need = _swatch_w(entry[0]) + _text_w(entry[1]) + 14
            if rows[-1] and used + need > width:
                rows.append([])
                used = 6
            rows[-1].append(entry)
            used += need
        return rows

    def _legend(self, canvas: np.ndarray, rows: list[list[tuple[str, str, Color]]], top: int) -> None:
        for i, row in enumerate(rows):
            c, mid = 6, top + i * LINE_H + LINE_H // 2
            for kind, name, colour in row:
                self._swatch(canvas, kind, colour, (c, mid))
                _text(canvas, name, (c + _swatch_w(kind), mid + 4))
                c += _swatch_w(kind) + _text_w(name) + 14

    @staticmethod
    def _swatch(canvas: np.ndarray, kind: str, colour: Color, at: tuple[int, int]) -> None:
        c, m = at
        if kind in ("line", "centre"):
            cv2.rectangle(canvas, (c, m - 4), (c + 17, m + 4), PATH_EDGE, -1)
            cv2.rectangle(canvas, (c, m - 3), (c + 17, m + 3), PATH if kind == "centre" else colour, -1)
            if kind == "centre":
                cv2.line(canvas, (c, m), (c + 17, m), colour, 1)
        elif kind == "box":
            cv2.rectangle(canvas, (c + 2, m - 5), (c + 14, m + 5), colour, -1)
        elif kind == "markers":  # every colour a marker can show, as the map draws them
            for i, rgb in enumerate(MARKER_COLOURS):
                x = c + 2 + MARKER_SWATCH_PX * i
                cv2.rectangle(canvas, (x, m - 5), (x + MARKER_SWATCH_PX - 2, m + 5),
                              tuple(int(255 * v) for v in rgb[::-1]), -1)
                cv2.rectangle(canvas, (x, m - 5), (x + MARKER_SWATCH_PX - 2, m + 5), colour, 1)
        elif kind == "dot":
            cv2.circle(canvas, (c + 8, m), 5, colour, -1, cv2.LINE_AA)
        elif kind == "thin":
            cv2.line(canvas, (c, m), (c + 17, m), colour, 2)
        elif kind == "start":
            cv2.circle(canvas, (c + 8, m), 5, colour, -1, cv2.LINE_AA)
            cv2.circle(canvas, (c + 8, m), 5, INK, 1, cv2.LINE_AA)
        elif kind == "goal":
            diamond = np.array([[c + 8, m - 6], [c + 14, m], [c + 8, m + 6], [c + 2, m]], np.int32)
            cv2.fillPoly(canvas, [diamond], colour, cv2.LINE_AA)
            cv2.polylines(canvas, [diamond], True, INK, 1, cv2.LINE_AA)
