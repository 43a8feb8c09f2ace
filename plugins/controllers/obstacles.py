"""What the pose controller must not drive into: unfamiliar ground ahead, seen in the frame.

Novel obstacles (a parked car, a barrier, a bin) never appear in the logs, so nothing labels them;
what the logs do show is every patch of the near field the robot has seen, by the row of the image
it was seen in. A patch of the lower image (the lower half of the grid of 8 x 8 patches) that
looks like none of them (its nearest neighbours among the data's patches are ``novel`` times
farther than the data's own neighbours are, at the 99th percentile of that row) is where the robot
has never been able to see ground: it is treated as blocked, from the ground distance of the lowest
such patch in its column outward (a column of the image is a bearing, a row a distance on the
ground plane). This is SCALE's anti-novelty at the scale of patches, and learns from what a robot's
log has (frames; the camera's mounting). The blocked points are kept in the odometry frame for
``memory_frames`` frames, so that an obstacle the robot turned away from is still avoided as it
passes it. The controller keeps pure pursuit's command while its next ``check_s`` seconds pass
``clearance_m`` clear of every blocked point; otherwise the clear arc nearest it, a little slower;
otherwise the clear command of a small dynamic window (two slower speeds, eleven turn rates) that
ends nearest a route node a few metres on, facing it; and when nothing is clear it turns on the
spot, the way it turned last.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from scaleframe.data.format import DatasetError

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

    def pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground points (x ahead, y left; metres) -> the pixel coordinates they are seen at (the
        inverse of :meth:`ground`); nan for points not in front of the camera."""
        ahead = np.asarray(x, np.float64) - self.forward
        s, c = math.sin(self.pitch), math.cos(self.pitch)
        denom = ahead * c + self.height * s
        ok = (ahead > 1e-3) & (denom > 1e-9)
        up = np.where(ok, (ahead * s - self.height * c) / np.where(ok, denom, 1.0), np.nan)
        t = self.height / (s - up * c)
        right = -np.asarray(y, np.float64) / t
        return self.size / 2 - up * self.focal, self.size / 2 + right * self.focal


def driven_patches(frames: np.ndarray, odom: np.ndarray, last: np.ndarray, collisions: np.ndarray,
                   camera: Camera, rows: range, ahead_m: float, half_width_m: float,
                   guard_frames: int = 5) -> np.ndarray:
    """``bool [len(frames), len(rows), S/8]``: the patches of each frame showing ground the robot
    drove over afterwards (its track, ``half_width_m`` either side of its centre, over the next
    ``ahead_m`` metres by odometry, up to ``guard_frames`` frames before a collision or to the
    trajectory's last frame ``last[i]``)."""
    cells = camera.size // PATCH
    out = np.zeros((len(frames), len(rows), cells), bool)
    offsets = np.linspace(-half_width_m, half_width_m, 9)
    for n, i in enumerate(frames):
        end = int(last[i])
        hit = np.nonzero(collisions[i:end + 1])[0]
        if len(hit):
            end = i + int(hit[0]) - guard_frames
        if end <= i:
            continue
        future = odom[i:end + 1].astype(np.float64)  # from the frame's own pose on
        rel = to_robot(future[:, :2], odom[i])
        yaw = np.unwrap(future[:, 2]) - float(odom[i, 2])
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(rel, axis=0).T))])
        if arc[-1] <= 0.0:
            continue
        # the track every 5 cm along, to ahead_m at most
        at = np.arange(0.0, min(float(arc[-1]), ahead_m) + 1e-9, 0.05)
        rel = np.stack([np.interp(at, arc, rel[:, 0]), np.interp(at, arc, rel[:, 1])], -1)
        yaw = np.interp(at, arc, yaw)
        # the track: points across the body at each pose (its left is (-sin, cos) of its heading)
        pts = (rel[:, None, :] + offsets[None, :, None] * np.stack([-np.sin(yaw), np.cos(yaw)], -1)[:, None, :])
        row, col = camera.pixel(pts[..., 0].ravel(), pts[..., 1].ravel())
        ok = np.isfinite(row) & (row >= rows.start * PATCH) & (row < rows.stop * PATCH) & (col >= 0) & \
            (col < camera.size)
        out[n, (row[ok] // PATCH).astype(int) - rows.start, (col[ok] // PATCH).astype(int)] = True
    return out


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

    def fit(self, rgb: np.ndarray, rows: range, rng: np.random.Generator, k: int = 5,
            driven: np.ndarray | None = None) -> dict[str, float]:
        """Reference patches of frames ``rgb`` (already sampled and distorted as wanted) in ``rows``:
        all of them, or only those ``driven`` marks (``bool [B, len(rows), S/8]``, see
        :func:`driven_patches`)."""
        raw = torch.from_numpy(patch_features(rgb, rows))
        self.feature_std.copy_(raw.reshape(-1, 7).std(0).clamp(min=1e-3))
        feats = self._features(rgb, rows, raw).reshape(-1, 7 + self.rows)
        if driven is not None:
            feats = feats[torch.from_numpy(driven.reshape(-1))]
            if len(feats) < 2:
                raise DatasetError("the obstacle model needs driven ground in the frames: none of their patches "
                                   "shows ground the robot drove over; check the dataset's odometry and "
                                   "controller.camera_*, or set controller.obstacle_ground=seen")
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

    def update(self, t: int, points: np.ndarray, odom: Any | None) -> np.ndarray:
        """Add this frame's points (robot frame); all remembered points, in the robot frame."""
        if odom is None:
            return points
        self.points = [(when, p) for when, p in self.points if t - when <= self.frames] + [(t, to_odom(points, odom))]
        return to_robot(np.concatenate([p for _, p in self.points]), odom)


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
