"""Where the robot is in the map's metric frame, held across frames: the ``pose`` controller's
``track`` estimate.

The map's pose graph (:mod:`scaleframe.navigation.pose_graph`) puts every node in one metric
frame. A node whose image the current frame sees (near, in front, facing the robot's way) tells
the robot where it is in that frame: the node's map pose composed with the inverse of the pose
network's estimate of the node. Wheel odometry carries that pose from frame to frame, so where no
node's view overlaps the frame (a turn on the spot, a junction, a detour around an obstacle) the
robot still knows where the route's nodes are: the map's poses seen from its own. Each frame's
agreeing measurements (:func:`consensus`) pull the held pose by ``gain``. A pose is taken up
afresh only where ``min_agree`` nodes agree on it, one pose frame after frame (the first of them
carried by odometry): at the start for ``confirm_frames`` frames, later for ``reset_frames``
frames in a row that put the robot at one other pose than the held one (it was carried off by
slip, or the map's frame changed under it). During a turn on the spot the network
says nonsense about views it does not see, but not the same nonsense frame after frame.

Poses are ``(x, y, yaw)`` arrays, composed with :mod:`scaleframe.navigation.pose_graph`'s
``compose`` and ``inverse``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scaleframe.navigation.pose_graph import compose, inverse, wrap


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
    min_agree: int = 2  # a pose is taken up afresh (none held, or the held one disagreed) when this many agree
    confirm_frames: int = 3  # and, with none held, on the same pose this many frames in a row


class MapPoseTracker:
    """The robot's pose in the map's metric frame, from node measurements and wheel odometry."""

    def __init__(self, settings: TrackerSettings | None = None) -> None:
        self.settings = settings or TrackerSettings()
        self.reset()

    def reset(self) -> None:
        self.pose: np.ndarray | None = None  # in the map's frame
        self.odom: np.ndarray | None = None  # the odometry the pose was last carried to
        self.disagreed = 0  # frames in a row whose agreeing nodes put the robot at another pose, the same one
        self.elsewhere: np.ndarray | None = None  # that pose (carried by odometry as the held one is)

    def drop(self) -> None:
        """Forget the held pose (the odometry it was carried to is kept)."""
        self.pose, self.disagreed, self.elsewhere = None, 0, None

    def predict(self, odom: tuple[float, float, float] | None) -> None:
        """Carry the held pose by the odometry's motion since the last frame."""
        if odom is None:
            return
        now = np.asarray(odom, np.float64)
        if self.odom is not None:
            motion = compose(inverse(self.odom), now)
            if self.pose is not None:
                self.pose = compose(self.pose, motion)
            if self.elsewhere is not None:
                self.elsewhere = compose(self.elsewhere, motion)
        self.odom = now

    def measurements(self, node_pose: np.ndarray, measured: np.ndarray,
                     by_network: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Map poses ``[K, 3]`` of nodes and the network's ``[K, 3]`` estimates of them in the robot's
        frame -> the robot's map pose by each node that can say (``[M, 3]``) and their weights. A
        node says when it is near, in front and faces the robot's way: by the held pose, or by the
        network's own heading estimate (``by_network``, or while there is no held pose), which is
        least reliable where the views do not overlap."""
        s = self.settings
        dist = np.hypot(measured[:, 0], measured[:, 1])
        bearing = np.abs(np.arctan2(measured[:, 1], measured[:, 0]))
        if self.pose is None or by_network:
            turn = np.abs(wrap(measured[:, 2]))
        else:
            turn = np.abs(wrap(node_pose[:, 2] - self.pose[2]))
        ok = np.isfinite(node_pose).all(-1) & (dist <= s.range_m) & (turn <= s.facing_rad) \
            & ((bearing <= s.bearing_rad) | (dist <= s.near_m))
        robot = np.stack([compose(node_pose[k], inverse(measured[k])) for k in np.flatnonzero(ok)]) \
            if ok.any() else np.zeros((0, 3))
        return robot, np.exp(-dist[ok] / 2.0)

    def _agreed(self, node_pose: np.ndarray, measured: np.ndarray) -> np.ndarray | None:
        """The pose at least ``min_agree`` nodes facing the robot's way by the network agree on, or None."""
        s = self.settings
        robot, weight = self.measurements(node_pose, measured, by_network=True)
        group = consensus(robot, weight, s.consensus_m, s.gate_rad)
        if group is None:
            return None
        near = (np.hypot(*(robot[:, :2] - group[0][:2]).T) <= s.consensus_m) \
            & (np.abs(wrap(robot[:, 2] - group[0][2])) <= s.gate_rad)
        return group[0] if int(near.sum()) >= s.min_agree else None

    def update(self, node_pose: np.ndarray, measured: np.ndarray) -> bool:
        """Take in this frame's measurements; True when the held pose is set."""
        s = self.settings
        if self.pose is None:
            agreed = self._agreed(node_pose, measured)
            if self._again(agreed) >= s.confirm_frames:
                self.pose, self.disagreed, self.elsewhere = agreed, 0, None
            return self.pose is not None
        robot, weight = self.measurements(node_pose, measured)
        agree = (np.hypot(*(robot[:, :2] - self.pose[:2]).T) <= s.gate_m) \
            & (np.abs(wrap(robot[:, 2] - self.pose[2])) <= s.gate_rad)
        if agree.any():
            group = consensus(robot[agree], weight[agree], s.consensus_m, s.gate_rad)
            assert group is not None
            target = group[0]
            step = np.array([*(target[:2] - self.pose[:2]), wrap(target[2] - self.pose[2])])
            self.pose = self.pose + s.gain * step
            self.pose[2] = wrap(self.pose[2])
            self.disagreed = 0
            return True
        agreed = self._agreed(node_pose, measured)  # nodes agree on another pose than the held one
        if self._again(agreed) >= s.reset_frames:
            self.pose, self.disagreed, self.elsewhere = agreed, 0, None
        return True

    def _again(self, agreed: np.ndarray | None) -> int:
        """Frames in a row the nodes agreed on one pose other than the held one, this one included."""
        s = self.settings
        if agreed is None:
            self.disagreed, self.elsewhere = 0, None
            return 0
        again = self.elsewhere is not None and self.disagreed > 0 \
            and math.dist(agreed[:2], self.elsewhere[:2]) <= s.gate_m \
            and abs(float(wrap(agreed[2] - self.elsewhere[2]))) <= s.gate_rad
        if again:  # measured against the streak's first pose, carried by odometry: nonsense drifts off it
            self.disagreed += 1
        else:
            self.disagreed, self.elsewhere = 1, agreed
        return self.disagreed

    @property
    def candidate(self) -> np.ndarray | None:
        """The pose nodes agree on while none is held (not yet confirmed), or None."""
        return self.elsewhere if self.pose is None else None

    def in_robot_frame(self, node_pose: np.ndarray) -> np.ndarray | None:
        """Map poses ``[K, 3]`` -> ``[K, 3]`` in the robot's frame, seen from the held pose (else the
        candidate nodes agree on); None without either."""
        robot = self.pose if self.pose is not None else self.candidate
        return None if robot is None else compose(inverse(robot), node_pose)
