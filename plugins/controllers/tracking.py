"""Where the robot is in the map's metric frame, held across frames: the ``pose`` controller's
``track`` estimate.

The map's pose graph (:mod:`scaleframe.navigation.pose_graph`) puts every node in one metric
frame. A node whose image the current frame sees (near, in front, facing the robot's way) tells
the robot where it is in that frame: the node's map pose composed with the inverse of the pose
network's estimate of the node. Wheel odometry carries that pose from frame to frame, so where no
node's view overlaps the frame (a turn on the spot, a junction, a detour around an obstacle) the
robot still knows where the route's nodes are: the map's poses seen from its own. Each frame's
agreeing measurements (:func:`consensus`) pull the held pose by ``gain``; measurements that
disagree with it for ``reset_frames`` frames in a row replace it (the robot was carried off by
slip, or the map's frame changed under it).

Poses are ``(x, y, yaw)`` arrays; ``compose(a, b)`` is ``b`` given in ``a``'s frame expressed in
``a``'s parent frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles to [-pi, pi)."""
    return np.remainder(np.asarray(angle) + math.pi, 2 * math.pi) - math.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Poses ``b`` (``[3]`` or ``[N, 3]``) given in the frame of pose ``a`` -> in ``a``'s parent frame."""
    b = np.asarray(b, np.float64)
    c, s = math.cos(a[2]), math.sin(a[2])
    x = a[0] + c * b[..., 0] - s * b[..., 1]
    y = a[1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[2] + b[..., 2])], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """The pose whose composition with ``a`` is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


def consensus(poses: np.ndarray, weights: np.ndarray, near_m: float,
              near_rad: float) -> tuple[np.ndarray, float] | None:
    """``[N, 3]`` estimates of one pose, ``[N]`` weights -> the weighted mean of the group of
    estimates within ``near_m`` and ``near_rad`` of one of them that weighs most, and its weight;
    None when nothing weighs."""
    if len(poses) == 0 or float(weights.max(initial=0.0)) <= 0.0:
        return None
    d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
    turn = np.abs(wrap(poses[:, None, 2] - poses[None, :, 2]))
    near = (d <= near_m) & (turn <= near_rad)
    support = near.astype(np.float64) @ weights
    best = int(np.argmax(support))
    w = weights * near[best]
    yaw = math.atan2(float(np.sum(w * np.sin(poses[:, 2]))), float(np.sum(w * np.cos(poses[:, 2]))))
    return np.array([np.average(poses[:, 0], weights=w), np.average(poses[:, 1], weights=w), yaw]), float(support[best])


@dataclass
class TrackerSettings:
    """How the held pose follows the measurements (the ``pose`` controller's ``track_*`` fields)."""

    gain: float = 0.3  # the share of the way to this frame's measurement the held pose moves
    gate_m: float = 2.0  # a measurement farther than this from the held pose disagrees with it
    gate_rad: float = 0.6  # likewise in heading
    reset_frames: int = 8  # this many frames of only disagreeing measurements replace the held pose
    range_m: float = 5.0  # a node farther than this (by the network) measures nothing
    facing_rad: float = 0.6  # nor one facing farther than this from the robot's way
    bearing_rad: float = 0.7  # nor one farther off the heading than this, unless within near_m
    near_m: float = 1.0
    consensus_m: float = 1.0  # measurements this near (and within gate_rad) agree


class MapPoseTracker:
    """The robot's pose in the map's metric frame, from node measurements and wheel odometry."""

    def __init__(self, settings: TrackerSettings | None = None) -> None:
        self.settings = settings or TrackerSettings()
        self.reset()

    def reset(self) -> None:
        self.pose: np.ndarray | None = None  # in the map's frame
        self.odom: np.ndarray | None = None  # the odometry the pose was last carried to
        self.disagreed = 0  # frames in a row whose measurements all disagreed with the pose
        self.measured = 0  # frames since the last measurement was taken in

    def predict(self, odom: tuple[float, float, float] | None) -> None:
        """Carry the held pose by the odometry's motion since the last frame."""
        if odom is None:
            return
        now = np.asarray(odom, np.float64)
        if self.pose is not None and self.odom is not None:
            self.pose = compose(self.pose, compose(inverse(self.odom), now))
        self.odom = now

    def measurements(self, node_pose: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map poses ``[K, 3]`` of nodes and the network's ``[K, 3]`` estimates of them in the robot's
        frame -> the robot's map pose by each node that can say (``[M, 3]``) and their weights."""
        s = self.settings
        dist = np.hypot(measured[:, 0], measured[:, 1])
        bearing = np.abs(np.arctan2(measured[:, 1], measured[:, 0]))
        # facing the robot's way: by the held pose where there is one (the network's own heading
        # estimate is least reliable where the views do not overlap), else by the network
        turn = np.abs(wrap(node_pose[:, 2] - self.pose[2])) if self.pose is not None else np.abs(wrap(measured[:, 2]))
        ok = np.isfinite(node_pose).all(-1) & (dist <= s.range_m) & (turn <= s.facing_rad) \
            & ((bearing <= s.bearing_rad) | (dist <= s.near_m))
        robot = np.stack([compose(node_pose[k], inverse(measured[k])) for k in np.flatnonzero(ok)]) \
            if ok.any() else np.zeros((0, 3))
        return robot, np.exp(-dist[ok] / 2.0)

    def update(self, node_pose: np.ndarray, measured: np.ndarray) -> bool:
        """Take in this frame's measurements; True when the held pose is set."""
        s = self.settings
        robot, weight = self.measurements(node_pose, measured)
        self.measured += 1
        if len(robot) == 0:
            return self.pose is not None
        if self.pose is None:
            group = consensus(robot, weight, s.consensus_m, s.gate_rad)
            if group is not None:
                self.pose, self.disagreed, self.measured = group[0], 0, 0
            return self.pose is not None
        agree = (np.hypot(*(robot[:, :2] - self.pose[:2]).T) <= s.gate_m) \
            & (np.abs(wrap(robot[:, 2] - self.pose[2])) <= s.gate_rad)
        if agree.any():
            group = consensus(robot[agree], weight[agree], s.consensus_m, s.gate_rad)
            assert group is not None
            target = group[0]
            step = np.array([*(target[:2] - self.pose[:2]), wrap(target[2] - self.pose[2])])
            self.pose = self.pose + s.gain * step
            self.pose[2] = wrap(self.pose[2])
            self.disagreed, self.measured = 0, 0
            return True
        self.disagreed += 1
        if self.disagreed >= s.reset_frames:
            group = consensus(robot, weight, s.consensus_m, s.gate_rad)
            if group is not None:
                self.pose, self.disagreed, self.measured = group[0], 0, 0
        return True

    def in_robot_frame(self, node_pose: np.ndarray) -> np.ndarray:
        """Map poses ``[K, 3]`` -> ``[K, 3]`` in the robot's frame (the held pose must be set)."""
        assert self.pose is not None
        return compose(inverse(self.pose), node_pose)
