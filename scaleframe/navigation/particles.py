"""Where the robot is, as poses in the map's pose-graph frame carried by odometry: the place
likelihood's belief (``navigation.belief_likelihood = "place"``; Monte Carlo localization).

The node belief of :class:`scaleframe.navigation.localization.BeliefTracker` moves along the map's
edges. It cannot hold a place between nodes: where a drive leaves the other trajectories' coverage
(no node within metres), its mass goes to whichever look-alike nodes match the frame least badly,
and it takes frames to come back once the drive is covered again: most of the node belief's
misses (results/NOTEBOOK.md, "The place belief carried by odometry").

Here the belief is ``particles`` poses ``(x, y, yaw)`` in the frame the map's pose graph gives its
nodes (``TopologicalMap.metric_pose``; one frame per connected part of the map):

- predict: every pose moves by the frame's wheel odometry (the motion since the last frame, in the
  robot's frame), with noise growing with the motion (without odometry: the noise alone);
- update: a pose is weighed by exp((s - s_max) / temperature), ``s`` the best place similarity of
  the frame to the nodes within ``near_m`` and ``near_rad`` of it, but no less than
  ``gap_similarity``, and ``s_max`` the frame's best match anywhere. A pose with no node near (the
  drive is off the map's coverage) counts ``gap_similarity``, and so does a pose whose nodes the
  frame matches worse: a weak match is a look-alike as often as not, and no evidence for or
  against a place, so the poses driven through a gap by odometry stay where look-alike nodes
  match the frame about as weakly;
- a share ``inject`` of the poses is drawn afresh every frame at the frame's best matches (the
  start, a kidnapped robot, a wrong belief), and the poses are resampled when their effective
  number falls below half;
- the localized node is the one most of the weight votes for: each pose votes for the node within
  ``node_m`` and ``near_rad`` of it that is nearest, counting a turn at 0.5 m per radian and each
  unit of similarity the node falls short of the best match at ``similarity_m`` metres (poses with
  no such node do not vote: a pose in a gap of the map's coverage says nothing of which node the
  robot is at; results/NOTEBOOK.md, "The place belief carried by odometry"); where no pose has one,
  each pose votes for the node nearest it.

"Lost" is the place likelihood's as before (:class:`BeliefTracker`): the frame's best match
anywhere below the map's calibrated threshold. Random draws come from one generator seeded by
``seed`` and reset with the belief, so a trial is repeatable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.pose_graph import compose, compose_rows, inverse, wrap

#: the pose graph's parts are placed this far apart (m) in one search tree, so no pose is ever
#: near a node of another part
PART_OFFSET_M = 1.0e5
#: the nodes looked at around each pose (its nearest, within ``near_m`` or ``node_m``)
NEAR_NODES = 16


@dataclass(frozen=True)
class ParticleSettings:
    """The ``navigation.particle_*`` fields (see :class:`scaleframe.navigation.config.NavigationConfig`)."""

    particles: int = 500
    temperature: float = 0.2
    near_m: float = 1.5
    near_rad: float = 0.6
    node_m: float = 3.0
    similarity_m: float = 5.0
    inject: float = 0.002
    candidates: int = 64
    noise_m: float = 0.03
    noise_per_m: float = 0.05
    noise_rad: float = 0.01
    noise_per_rad: float = 0.05
    seed: int = 0


def low_variance_indices(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Which of ``len(weights)`` particles each resampled one copies: low-variance (systematic)
    resampling, one random offset and evenly spaced points through the cumulative weight."""
    n = len(weights)
    at = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(weights), at), n - 1)


class ParticleBelief:
    """Monte Carlo localization over the map's pose graph with the place likelihood (module doc).

    ``node_pose [M, 3]``: the nodes' pose-graph poses; ``graph``: the map's edges (its connected
    parts are the pose graph's frames); ``gap_similarity``: what a pose near no node counts as
    (module doc)."""

    def __init__(self, node_pose: np.ndarray, graph: object, gap_similarity: float,
                 settings: ParticleSettings) -> None:
        self.settings = settings
        self.pose = np.asarray(node_pose, np.float64)
        if self.pose.ndim != 2 or self.pose.shape[1] != 3 or not np.isfinite(self.pose).all():
            raise ValueError("the particle belief needs every node's pose-graph pose, finite, [M, 3]")
        self.part = connected_components(graph, directed=False)[1].astype(np.int64)
        self.tree = cKDTree(self._keyed(self.pose[:, :2], self.part))
        self.gap_similarity = float(gap_similarity)
        self.reset()

    def reset(self) -> None:
        """Forget the poses (a new trial), and start the random draws again from the seed."""
        self.rng = np.random.default_rng([self.settings.seed, 11])
        self.particles: np.ndarray | None = None  # [P, 3] poses
        self.particle_part = np.zeros(0, np.int64)  # [P] the pose graph part each pose is in
        self.weights = np.zeros(0)
        self.last_odom: np.ndarray | None = None

    @staticmethod
    def _keyed(xy: np.ndarray, part: np.ndarray) -> np.ndarray:
        return xy + (part * PART_OFFSET_M)[:, None]

    def _draw(self, count: int, ids: np.ndarray, sims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``count`` poses about the frame's best matches ``ids`` (similarities ``sims``), each
        drawn by its likelihood."""
        p = np.exp((sims - sims.max()) / self.settings.temperature)
        pick = ids[self.rng.choice(len(ids), size=count, p=p / p.sum())]
        spread = self.rng.normal(0.0, 1.0, (count, 3)) * np.array([0.3, 0.3, 0.1])
        return self.pose[pick] + spread, self.part[pick]

    def _predict(self, odom: np.ndarray | None) -> None:
        cfg = self.settings
        assert self.particles is not None
        n = len(self.particles)
        motion = np.zeros(3)
        if odom is not None and self.last_odom is not None:
            motion = compose(inverse(self.last_odom), odom[None])[0]
        dist, turn = float(np.hypot(motion[0], motion[1])), abs(float(motion[2]))
        if odom is None:  # no odometry: the poses spread as if the robot might have driven a step
            dist = 0.2
        sigma = np.array([cfg.noise_m + cfg.noise_per_m * dist, cfg.noise_m + cfg.noise_per_m * dist,
                          cfg.noise_rad + cfg.noise_per_rad * turn + cfg.noise_per_m * dist])
        self.particles = compose_rows(self.particles, motion + self.rng.normal(0.0, 1.0, (n, 3)) * sigma)

    def _near(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For each pose, its ``NEAR_NODES`` nearest nodes within ``max(near_m, node_m)`` facing
        within ``near_rad``: their ids (0 where none), distances, turns, and which of them count."""
        assert self.particles is not None
        cfg = self.settings
        keys = self._keyed(self.particles[:, :2], self.particle_part)
        dist, ids = self.tree.query(keys, k=min(NEAR_NODES, len(self.pose)),
                                    distance_upper_bound=max(cfg.near_m, cfg.node_m))
        dist, ids = dist.reshape(len(keys), -1), ids.reshape(len(keys), -1)
        ok = ids < len(self.pose)
        ids = np.where(ok, ids, 0)
        turn = np.abs(wrap(self.pose[ids, 2] - self.particles[:, None, 2]))
        return ids, dist, turn, ok & (turn <= cfg.near_rad)

    def step(self, index: PlaceIndex, place: torch.Tensor, odom: np.ndarray | None) -> tuple[int, float]:
        """One frame: ``place [D]`` its place descriptor (``index``: the map nodes'), ``odom`` its
        odometry (x, y, yaw) or None; the localized node and the frame's best match anywhere."""
        cfg = self.settings
        top, top_sims = index.search(place, cfg.candidates)
        top_sims = top_sims.numpy().astype(np.float64)
        best = float(top_sims[0])
        odom = None if odom is None else np.asarray(odom, np.float64)
        if self.particles is None:
            self.particles, self.particle_part = self._draw(cfg.particles, top, top_sims)
            self.weights = np.full(cfg.particles, 1.0 / cfg.particles)
        else:
            self._predict(odom)
            fresh = int(round(cfg.inject * len(self.particles)))
            if fresh:
                idx = self.rng.choice(len(self.particles), size=fresh, replace=False)
                self.particles[idx], self.particle_part[idx] = self._draw(fresh, top, top_sims)
                self.weights[idx] = 1.0 / len(self.particles)
        self.last_odom = odom
        ids, dist, turn, facing = self._near()
        seen = np.unique(ids[facing])
        sims = np.full(ids.shape, -1.0)  # of the facing nodes (the others are masked out below)
        if len(seen):
            sims[facing] = index.similarities(place, seen).numpy().astype(np.float64)[
                np.searchsorted(seen, ids[facing])]
        s = np.where(facing & (dist <= cfg.near_m), sims, -np.inf).max(1)
        s = np.maximum(s, self.gap_similarity)  # near no node, or a worse match: as likely as a gap
        w = self.weights * np.exp((s - best) / cfg.temperature)
        total = float(w.sum())
        self.weights = w / total if total > 0 else np.full(len(w), 1.0 / len(w))
        node = self._vote(ids, np.where(facing & (dist <= cfg.node_m),
                                        dist + 0.5 * turn + cfg.similarity_m * (best - sims), np.inf))
        if 1.0 / float((self.weights**2).sum()) < 0.5 * len(self.weights):
            self._resample()
        return node, best

    def _vote(self, ids: np.ndarray, score: np.ndarray) -> int:
        """The node the weight votes for: each pose's lowest ``score`` among its ``ids``, the poses
        with none left out; where no pose has one (the robot is in a gap of the map's coverage),
        each pose's nearest node."""
        assert self.particles is not None
        pick = np.argmin(score, 1)
        rows = np.arange(len(ids))
        near = np.isfinite(score[rows, pick])
        if near.any():
            node, weights = ids[rows, pick][near], self.weights[near]
        else:
            node = self.tree.query(self._keyed(self.particles[:, :2], self.particle_part))[1]
            weights = self.weights
        return int(np.argmax(np.bincount(node, weights=weights, minlength=len(self.pose))))

    def _resample(self) -> None:
        """Systematic resampling to equal weights."""
        assert self.particles is not None
        idx = low_variance_indices(self.weights, self.rng)
        self.particles, self.particle_part = self.particles[idx], self.particle_part[idx]
        self.weights = np.full(len(idx), 1.0 / len(idx))
