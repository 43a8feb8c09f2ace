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
        for sq in lay.squares:
            self._poly(img, sq.corners(), SQUARE)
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
        for t in lay.trees:
            cv2.circle(img, tuple(self.to_px((t.x, t.y))), max(16, round(t.crown * s * 16)), TREE,
                       -1, cv2.LINE_AA, shift=4)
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
