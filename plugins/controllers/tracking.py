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

from scaleframe.navigation.particles import low_variance_indices
from scaleframe.navigation.pose_graph import compose, compose_rows, inverse, wrap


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


def in_view(node_pose: np.ndarray, measured: np.ndarray, range_m: float, bearing_rad: float,
            near_m: float) -> np.ndarray:
    """``[K]`` bool: the nodes with a map pose that the network puts within ``range_m`` and in front
    (within ``bearing_rad`` of the heading, or within ``near_m``); which way they face is the
    caller's to check."""
    dist = np.hypot(measured[:, 0], measured[:, 1])
    bearing = np.abs(np.arctan2(measured[:, 1], measured[:, 0]))
    return np.isfinite(node_pose).all(-1) & (dist <= range_m) & ((bearing <= bearing_rad) | (dist <= near_m))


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
        if self.pose is None or by_network:
            turn = np.abs(wrap(measured[:, 2]))
        else:
            turn = np.abs(wrap(node_pose[:, 2] - self.pose[2]))
        ok = in_view(node_pose, measured, s.range_m, s.bearing_rad, s.near_m) & (turn <= s.facing_rad)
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

    def update(self, node_pose: np.ndarray, measured: np.ndarray, at: np.ndarray | None = None) -> bool:
        """Take in this frame's measurements; True when the held pose is set. ``at``, the localized
        node's map pose, weighs nothing here (the pose controller drops a held pose far from it)."""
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


@dataclass
class ParticleSettings:
    """How the ``particles`` estimate weighs what it sees (the ``pose`` controller's ``particle_*``
    fields and the shared ``track_*`` gates)."""

    count: int = 1024
    range_m: float = 5.0  # a node farther than this (by the network) measures nothing
    facing_rad: float = 0.6  # nor one facing farther than this from the robot's way (by the network)
    bearing_rad: float = 0.7  # nor one farther off the heading than this, unless within near_m
    near_m: float = 1.0
    sigma_m: float = 0.3  # a measurement's spread in position at the node ...
    sigma_per_m: float = 0.15  # ... growing by this per metre to the node
    sigma_rad: float = 0.2  # and in heading
    outlier: float = 0.1  # the likelihood of a measurement that is nonsense, against 1 at its peak
    temper: float = 0.5  # each frame's likelihood to this power: one frame's errors repeat in the next
    at_sigma_m: float = 1.0  # localization: the robot within about this of the node it is localized at
    at_sigma_rad: float = 0.6  # and facing about its way
    at_outlier: float = 0.2
    init_m: float = 0.8  # a cloud taken up afresh: spread about the localized node
    slip: float = 0.05  # odometry's error: this share of each frame's motion, ...
    slip_m: float = 0.01  # ... this much more in position ...
    slip_rad: float = 0.01  # ... and in heading, per frame
    jitter_m: float = 0.03  # spread added after resampling
    jitter_rad: float = 0.02
    mode_m: float = 0.75  # the estimate: the weighted mean of the particles this near the densest one
    mode_rad: float = 0.4
    mode_centres: int = 64  # of this many drawn by weight
    seed: int = 0


class ParticlePoseTracker:
    """The robot's pose in the map's metric frame as a particle filter (Monte Carlo localization)
    over the pose graph: odometry carries the particles, and each frame's node measurements and the
    node the robot is localized at weigh them, each with a floor for nonsense (a measurement 4 m off
    lowers a particle's weight by ``outlier``, not to nothing). Where :class:`MapPoseTracker` holds
    one pose and takes up another only when nodes agree frame after frame, this keeps every pose the
    frames allow until the frames tell them apart, so a wrong measurement is outvoted rather than
    adopted, and a frame with nothing to measure keeps what the last ones said.

    Same interface as :class:`MapPoseTracker` (whose ``update`` takes, and ignores, the localized
    node's map pose too). Deterministic: the random stream restarts at ``reset``."""

    def __init__(self, settings: ParticleSettings | None = None) -> None:
        self.settings = settings or ParticleSettings()
        self.reset()

    def reset(self) -> None:
        self.particles: np.ndarray | None = None  # [N, 3] in the map's frame
        self.weights = np.zeros(0)
        self.odom: np.ndarray | None = None
        self.pose: np.ndarray | None = None
        self._at: np.ndarray | None = None  # the localized node's pose that last weighed the particles
        self.rng = np.random.default_rng(self.settings.seed)

    def drop(self) -> None:
        """Forget the particles (the odometry they were carried to is kept)."""
        self.particles, self.pose, self._at = None, None, None

    def predict(self, odom: tuple[float, float, float] | None) -> None:
        """Carry the particles by the odometry's motion since the last frame, with its error."""
        if odom is None:
            return
        now = np.asarray(odom, np.float64)
        if self.odom is not None and self.particles is not None:
            s = self.settings
            motion = compose(inverse(self.odom), now)
            n = len(self.particles)
            step = math.hypot(motion[0], motion[1])
            spread = np.array([s.slip * step + s.slip_m, s.slip * step + s.slip_m,
                               s.slip * (abs(motion[2]) + step) + s.slip_rad])
            self.particles = compose_rows(self.particles, motion + self.rng.standard_normal((n, 3)) * spread)
            if self.pose is not None:
                self.pose = compose(self.pose, motion)
        self.odom = now

    def measurements(self, node_pose: np.ndarray, measured: np.ndarray,
                     by_network: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The nodes that can say where the robot is (near, in front and facing its way by the
        network's estimate, and by the held heading unless ``by_network`` or none is held) -> their
        map poses ``[M, 3]`` and the network's estimates ``[M, 3]``."""
        s = self.settings
        ok = in_view(node_pose, measured, s.range_m, s.bearing_rad, s.near_m) \
            & (np.abs(wrap(measured[:, 2])) <= s.facing_rad)
        if self.pose is not None and not by_network:
            # and facing the robot's way by the held heading too: where the views do not overlap the
            # network is often sure of a wrong pose (its heading as well)
            ok &= np.abs(wrap(np.nan_to_num(node_pose[:, 2]) - self.pose[2])) <= s.facing_rad
        return node_pose[ok], measured[ok]

    def update(self, node_pose: np.ndarray, measured: np.ndarray, at: np.ndarray | None = None) -> bool:
        """Weigh the particles by this frame's measurements and by ``at`` (the map pose of the node
        the robot is localized at, or None); True when there is an estimate."""
        s = self.settings
        if at is not None and not np.isfinite(at).all():
            at = None
        nodes, seen = self.measurements(node_pose, measured)
        if self.particles is None:
            if at is None:
                return False
            self._take_up(at, nodes, seen)
        log_w = np.log(np.maximum(self.weights, 1e-300))
        if len(nodes):
            # each node as each particle would see it [N, M, 3], against what the network says
            p = self.particles
            c, sn = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
            dx, dy = nodes[None, :, 0] - p[:, 0:1], nodes[None, :, 1] - p[:, 1:2]
            ex, ey = c * dx + sn * dy - seen[None, :, 0], -sn * dx + c * dy - seen[None, :, 1]
            turn = wrap(nodes[None, :, 2] - p[:, 2:3] - seen[None, :, 2]) / s.sigma_rad
            sigma = s.sigma_m + s.sigma_per_m * np.hypot(seen[:, 0], seen[:, 1])
            err2 = (ex * ex + ey * ey) / (sigma * sigma) + turn * turn
            log_w += s.temper * np.log(s.outlier + np.exp(-0.5 * err2)).sum(1)
        if at is not None and (self._at is None or not np.array_equal(at, self._at)):
            # only when it changes: the node the robot stays at for many frames is one measurement
            self._at = np.array(at, np.float64)
            err = np.hypot(self.particles[:, 0] - at[0], self.particles[:, 1] - at[1]) / s.at_sigma_m
            turn = wrap(self.particles[:, 2] - at[2]) / s.at_sigma_rad
            log_w += s.temper * np.log(s.at_outlier + np.exp(-0.5 * (err ** 2 + turn ** 2)))
        log_w -= log_w.max()
        w = np.exp(log_w)
        self.weights = w / w.sum()
        if 1.0 / float(np.sum(self.weights ** 2)) < 0.5 * len(self.weights):
            self._resample()
        self.pose = self._estimate()
        return True

    def _take_up(self, at: np.ndarray, nodes: np.ndarray, seen: np.ndarray) -> None:
        """A fresh cloud about the localized node: half facing its way, half where the nodes in view
        put the robot (all about the node when none is)."""
        s = self.settings
        n = s.count
        base = np.broadcast_to(at, (n, 3)).copy()
        if len(nodes):
            by_node = np.stack([compose(p, inverse(m)) for p, m in zip(nodes, seen, strict=True)])
            pick = self.rng.integers(0, len(by_node), n // 2)
            base[: n // 2] = by_node[pick]
        base[:, :2] += self.rng.normal(0.0, s.init_m, (n, 2))
        base[:, 2] = wrap(base[:, 2] + self.rng.normal(0.0, s.at_sigma_rad, n))
        self.particles, self.weights = base, np.full(n, 1.0 / n)

    def _resample(self) -> None:
        """Low-variance resampling, then a little spread so the copies part again."""
        s = self.settings
        n = len(self.weights)
        idx = low_variance_indices(self.weights, self.rng)
        assert self.particles is not None
        p = self.particles[idx].copy()
        p[:, :2] += self.rng.normal(0.0, s.jitter_m, (n, 2))
        p[:, 2] = wrap(p[:, 2] + self.rng.normal(0.0, s.jitter_rad, n))
        self.particles, self.weights = p, np.full(n, 1.0 / n)

    def _estimate(self) -> np.ndarray | None:
        """The weighted mean of the particles near the one with the most weight about it."""
        if self.particles is None:
            return None
        s = self.settings
        p, w = self.particles, self.weights
        pick = np.unique(np.minimum(np.searchsorted(np.cumsum(w), (np.arange(s.mode_centres) + 0.5)
                                                    / s.mode_centres), len(w) - 1))
        cos, sin = np.cos(p[:, 2]), np.sin(p[:, 2])
        d2 = (p[pick, None, 0] - p[None, :, 0]) ** 2 + (p[pick, None, 1] - p[None, :, 1]) ** 2
        same = cos[pick, None] * cos[None, :] + sin[pick, None] * sin[None, :]  # cos of the heading difference
        near = (d2 <= s.mode_m ** 2) & (same >= math.cos(s.mode_rad))
        g = w * near[int(np.argmax(near @ w))]
        total = g.sum()
        return np.array([g @ p[:, 0] / total, g @ p[:, 1] / total, math.atan2(g @ sin, g @ cos)])

    def in_robot_frame(self, node_pose: np.ndarray) -> np.ndarray | None:
        return None if self.pose is None else compose(inverse(self.pose), node_pose)
