"""Localization: which map node is the robot at, or is it lost?

V(z_t, z_node) is evaluated in one batch over a window of candidate nodes around the last node
(its neighbours by index and in the graph). When the best value in the window is below V_loc, a
global search follows: the ``prefilter`` nodes nearest in latent space (exact, by one matrix
product; on very large maps in a PCA projection of the latents) are re-ranked by V. The robot is
lost when even the global best is below V_loc.

Candidates are always kept as **global node ids**: the index of the best candidate within the
window is mapped back through the candidate array, never used as a node id itself (a classic bug
in topological navigation code).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from scaleframe.errors import ConfigError
from scaleframe.interfaces import DeployedModel
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.particles import ParticleBelief, ParticleSettings
from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.topological_map import TopologicalMap


@dataclass(frozen=True)
class Localization:
    node: int  # best node (global id), also when lost
    value: float  # V(z_t, z_node)
    lost: bool
    # "window", "global", "belief", "particles" (the place likelihood's poses carried by odometry),
    # or "place" (the goal image, by its place descriptor)
    searched: str
    # a novelty and its threshold: the trial's events and rows keep these columns, which no
    # navigator fills since the novelty gate was retired (issue #41)
    novelty: float | None = None
    novelty_threshold: float | None = None
    # the place likelihood's best match anywhere on the map, and the similarity below which the
    # robot counts as lost (``navigation.belief_likelihood = "place"``)
    place_similarity: float | None = None
    place_threshold: float | None = None
    # the frame's ground novelty, when ``navigation.lost_ground_quantile`` gates "lost" on it
    ground: float | None = None
    ground_threshold: float | None = None
    # the best place match compared with ``place_threshold`` (the frame's own)
    place_mean: float | None = None
    # the signals that found the robot lost, in the order checked: "place" (the place match) or
    # "value" (V against V_loc), whichever localizes, then "ground" (the gate); set
    # by the navigator, empty while localized
    lost_by: tuple[str, ...] = ()

    @property
    def signal(self) -> str:
        """The signal this localization itself is decided by: "place" (the place likelihood's
        match against its calibrated threshold), "value" (V of the best node against V_loc), or
        "truth" (a diagnostic that reads the simulator's pose)."""
        if self.searched.startswith("truth"):
            return "truth"
        return "place" if self.place_threshold is not None else "value"

    @property
    def novel(self) -> bool:
        """Lost because the frames look unlike the map's, whatever V says."""
        return self.novelty is not None and self.novelty_threshold is not None \
            and self.novelty > self.novelty_threshold

    @property
    def off_ground(self) -> bool:
        """Lost because the ground just ahead is unlike the ground the data drove on."""
        return self.ground is not None and self.ground_threshold is not None \
            and self.ground > self.ground_threshold


def best_of(values: torch.Tensor, candidates: np.ndarray) -> tuple[int, float]:
    """The global node id and value of the best candidate: ``candidates[argmax(values)]``."""
    local = int(torch.argmax(values))
    return int(candidates[local]), float(values[local])


class Localizer:
    """Latent and V search over a map's nodes; ``place``: the nodes' place descriptors, for the
    ``place`` likelihood of :class:`BeliefTracker`."""

    def __init__(self, tmap: TopologicalMap, model: DeployedModel, config: NavigationConfig,
                 place: PlaceIndex | None = None) -> None:
        self.map, self.model, self.config, self.place = tmap, model, config, place
        self.latents = tmap.latents.float().contiguous()
        self.neighbours = tmap.neighbours()
        # the prefilter's space: the latents themselves, or their leading principal components
        self.mean = torch.zeros(self.latents.shape[1])
        self.basis: torch.Tensor | None = None
        keys = self.latents
        if tmap.num_nodes >= config.exact_prefilter_below and config.prefilter_dims < self.latents.shape[1]:
            sample = self.latents[torch.randperm(tmap.num_nodes, generator=torch.Generator().manual_seed(0))[:20_000]]
            self.mean = sample.mean(0)
            _, _, vh = torch.linalg.svd(sample - self.mean, full_matrices=False)
            self.basis = vh[: config.prefilter_dims].T.contiguous()
            keys = (self.latents - self.mean) @ self.basis
        self.keys = keys.contiguous()
        self.sq_norms = (self.keys**2).sum(1)

    def window(self, last: int) -> np.ndarray:
        """Global ids of the nodes near ``last``: +-window by index on its trajectory, and graph neighbours."""
        w = self.config.window
        same = np.arange(max(0, last - w), min(self.map.num_nodes, last + w + 1))
        same = same[self.map.trajectory[same] == self.map.trajectory[last]]
        return np.union1d(same, self.neighbours[last])

    @torch.no_grad()
    def nearest(self, z: torch.Tensor, k: int) -> np.ndarray:
        """Global ids of the k nodes nearest to z in the prefilter space (squared L2, one matrix product)."""
        q = z.reshape(-1) if self.basis is None else (z.reshape(-1) - self.mean) @ self.basis
        d = self.sq_norms - 2.0 * (self.keys @ q)
        k = min(k, self.map.num_nodes)
        return torch.topk(d, k, largest=False).indices.numpy()

    @torch.no_grad()
    def values(self, z: torch.Tensor, nodes: np.ndarray) -> torch.Tensor:
        idx = torch.from_numpy(np.asarray(nodes, dtype=np.int64))
        return self.model.value(z.reshape(1, -1).expand(len(idx), -1), self.latents[idx])

    def localize(self, z: torch.Tensor, last: int | None, candidates: int | None = None) -> Localization:
        """The best node by V in the window around ``last``, else among the ``candidates``
        (default ``prefilter``) latent nearest nodes of the whole map."""
        v_loc = self.config.v_loc
        if last is not None:
            cand = self.window(last)
            node, value = best_of(self.values(z, cand), cand)
            if value >= v_loc:
                return Localization(node, value, False, "window")
        cand = self.nearest(z, candidates or self.config.prefilter)
        node, value = best_of(self.values(z, cand), cand)
        return Localization(node, value, value < v_loc, "global")


#: the place belief's poses: how many, the similarity a pose near no node counts (and one whose
#: nodes the frame matches worse: a weak match is a look-alike as often as not), and the share
#: drawn anew each frame about the frame's best matches (the start, a kidnapped robot)
PARTICLES = 500
PARTICLE_GAP_SIMILARITY = 0.75
PARTICLE_INJECT = 0.002
#: the place belief's vote: a pose votes for the nearest node within this many metres (poses with
#: none do not vote) ...
PARTICLE_NODE_M = 3.0
#: ... each unit of similarity a node falls short of the frame's best match counted at this many
PARTICLE_SIMILARITY_M = 5.0
#: V's node belief: its chance of being anywhere each frame (kidnapping, a wrong belief), of
#: staying at a node from one frame to the next, the temperature of its likelihood exp(V / T)
#: (V in steps), and how many nodes of its mass V scores every frame
BELIEF_EPS = 1e-4
BELIEF_STAY = 0.8
BELIEF_TEMPERATURE = 5.0
BELIEF_SUPPORT = 256


def particle_settings(config: NavigationConfig) -> ParticleSettings:
    """The particle belief's settings: the ``navigation.particle*`` fields and the fixed ones above."""
    return ParticleSettings(
        particles=PARTICLES, temperature=config.particle_temperature, near_m=config.particle_near_m,
        near_rad=config.particle_near_rad, node_m=PARTICLE_NODE_M,
        similarity_m=PARTICLE_SIMILARITY_M, inject=PARTICLE_INJECT,
        candidates=config.particle_candidates, noise_m=config.particle_noise_m,
        noise_per_m=config.particle_noise_per_m, noise_rad=config.particle_noise_rad,
        noise_per_rad=config.particle_noise_per_rad, seed=config.particle_seed)


class BeliefTracker:
    """A discrete Bayes filter over the map's nodes (the ``bayes`` localization).

    One frame is often not enough to tell two places apart (perceptual aliasing: V ranks the true
    node first for about 55 % of single frames on the garden), but a wrong match rarely stays
    consistent as the robot moves, while the true one moves along the map's edges with it. The
    belief b over nodes is therefore carried from frame to frame:

    - predict: b <- (1 - eps) * T^T b + eps / M (eps: ``BELIEF_EPS``), where T stays at a node
      with ``BELIEF_STAY`` and moves to each successor along an edge with the rest (the robot covers a
      1 m node in about 5 frames);
    - update: b <- b * exp(V(z_t, z_n) / T) (T: ``BELIEF_TEMPERATURE``), V evaluated in one batch
      on the nodes that hold the belief's mass (its ``BELIEF_SUPPORT`` largest) and the latent prefilter's candidates;
      every other node gets the likelihood of V_min (it looks like nowhere in particular).

    With the ``place`` likelihood the belief is poses in the map's pose-graph frame carried by the
    frames' odometry and weighed by the place descriptors' similarity instead of a belief over
    nodes (:class:`scaleframe.navigation.particles.ParticleBelief`): it holds the robot's place
    where no node is near.

    The localized node is the belief's mode; the robot is lost when V at that node is below V_loc
    (with the ``place`` likelihood: when the best place match on the whole map is below the
    threshold :meth:`PlaceIndex.lost_threshold` calibrates on the map's own nodes).
    Candidates are global node ids throughout, as in :class:`Localizer`.
    """

    def __init__(self, localizer: Localizer) -> None:
        self.localizer = localizer
        cfg = localizer.config
        self.config, self.v_min = cfg, localizer.model.v_min  # V of a node that is nowhere near
        self.m = localizer.map.num_nodes
        adj = localizer.map.graph()  # a fresh matrix: its weights become ones in place
        adj.data[:] = 1.0
        adj.setdiag(0.0)
        adj.eliminate_zeros()
        out_degree = np.asarray(adj.sum(1)).ravel()
        move = np.where(out_degree > 0, (1.0 - BELIEF_STAY) / np.maximum(out_degree, 1), 0.0)
        stay = np.where(out_degree > 0, BELIEF_STAY, 1.0)
        self.transition_t = (sp.diags(move) @ adj + sp.diags(stay)).T.tocsr()  # column-stochastic
        self.belief: np.ndarray | None = None
        self.place_threshold: float | None = None
        if cfg.belief_likelihood == "place":
            if localizer.place is None:
                raise ValueError("the place likelihood needs the map's place descriptors (Localizer.place)")
            self.place_threshold = localizer.place.lost_threshold(cfg.lost_place_quantile)
        self.particles: ParticleBelief | None = None
        if cfg.belief_likelihood == "place":
            tmap = localizer.map
            if tmap.metric_pose is None or len(tmap.metric_pose) != tmap.num_nodes:
                raise ConfigError("navigation.belief_likelihood = 'place' needs the map's pose-graph node poses "
                                  "(metric_pose); build the map again with `scaleframe map`, "
                                  "or set navigation.belief_likelihood=value")
            self.particles = ParticleBelief(tmap.metric_pose, adj, PARTICLE_GAP_SIMILARITY, particle_settings(cfg))

    def reset(self) -> None:
        self.belief = None
        if self.particles is not None:
            self.particles.reset()

    @torch.no_grad()
    def localize(self, z: torch.Tensor, place: torch.Tensor | None = None,
                 odom: np.ndarray | None = None) -> Localization:
        """The belief's mode after frame latent ``z`` (and, for the ``place`` likelihood, the
        frame's place descriptor ``place [D]``; ``odom``: its wheel odometry (x, y, yaw), which
        the place likelihood's poses move by)."""
        cfg = self.config
        if self.particles is not None:
            if place is None:
                raise ValueError("the place likelihood needs the frame's place descriptor")
            return self._localize_particles(z, place, odom)
        if self.belief is None:
            prior = np.full(self.m, 1.0 / self.m)
        else:
            prior = (1.0 - BELIEF_EPS) * (self.transition_t @ self.belief) + BELIEF_EPS / self.m
        support = min(BELIEF_SUPPORT, self.m)
        held = np.argpartition(-prior, support - 1)[:support] if self.belief is not None else np.zeros(0, np.int64)
        cand = np.union1d(held, self.localizer.nearest(z, cfg.prefilter))
        values = self.localizer.values(z, cand).numpy().astype(np.float64)
        log_like = np.full(self.m, self.v_min / BELIEF_TEMPERATURE)
        log_like[cand] = np.maximum(values, self.v_min) / BELIEF_TEMPERATURE
        log_post = np.log(np.maximum(prior, 1e-300)) + log_like
        log_post -= log_post.max()
        post = np.exp(log_post)
        self.belief = post / post.sum()
        node = int(np.argmax(self.belief))
        at = np.searchsorted(cand, node)
        value = float(values[at]) if at < len(cand) and cand[at] == node else \
            float(self.localizer.values(z, np.array([node]))[0])
        return Localization(node, value, value < cfg.v_loc, "belief")

    def _localize_particles(self, z: torch.Tensor, place: torch.Tensor, odom: np.ndarray | None) -> Localization:
        assert self.particles is not None and self.localizer.place is not None
        node, best = self.particles.step(self.localizer.place, place, odom)
        return self._placed(z, node, best, "particles")

    def _placed(self, z: torch.Tensor, node: int, best: float, searched: str) -> Localization:
        """The place likelihood's localization at ``node`` (V there), lost while the frame's best
        match anywhere (``best``) is below the threshold."""
        assert self.place_threshold is not None
        value = float(self.localizer.values(z, np.array([node]))[0])
        return Localization(node, value, best < self.place_threshold, searched, place_similarity=best,
                            place_threshold=self.place_threshold, place_mean=best)
