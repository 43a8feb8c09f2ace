"""The topological map: nodes are dataset frames, edges are what V says is reachable.

Nodes are kept along each trajectory whenever the robot moved >= 1 m or turned >= 0.5 rad by
odometry since the last kept node. Edges: consecutive nodes of a trajectory, and i -> j wherever
V(z_i, z_j) >= V_edge; the weight of an edge is -V(z_i, z_j) (steps), so route search finds the
fewest expected steps. Edges V doubts both ways (V_ij and V_ji below ``prune_below``) are pruned,
which removes trajectory edges across a collision or a teleport-like gap.

Places that look alike (perceptual aliasing: grass, trees and paving repeat) make V vouch for
pairs of frames that are far apart, and one such "wormhole" edge sends routes through walls. An
edge that is not a trajectory step must therefore be backed by a sequence (sequence matching, as
in SeqSLAM): the nodes before and after i must match the nodes before and after j, the median of
V(z_{i+k}, z_{j+k}) over k = -s..s (k != 0, within each node's own trajectory) at least V_edge.

Candidate pairs for V come from each node's nearest neighbours in latent space, so building is
O(M k) value evaluations instead of O(M^2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import scipy.sparse as sp
import torch

from scaleframe.data.format import DatasetError
from scaleframe.data.reader import OfflineDataset
from scaleframe.errors import ScaleframeError
from scaleframe.interfaces import DeployedModel
from scaleframe.navigation.config import MapConfig

MAP_FORMAT_VERSION = 1


class MapError(ScaleframeError):
    exit_code = 2


def select_nodes(odom: np.ndarray, traj_start: np.ndarray, traj_length: np.ndarray, config: MapConfig
                 ) -> np.ndarray:
    """Global frame indices kept as nodes (odometry only, trajectory by trajectory)."""
    keep: list[int] = []
    for start, length in zip(traj_start, traj_length, strict=True):
        last = int(start)
        keep.append(last)
        for i in range(int(start) + 1, int(start + length)):
            moved = float(np.hypot(*(odom[i, :2] - odom[last, :2])))
            turned = abs(float(np.angle(np.exp(1j * (odom[i, 2] - odom[last, 2])))))
            if moved >= config.node_min_distance_m or turned >= config.node_min_turn_rad:
                keep.append(i)
                last = i
    return np.asarray(keep, dtype=np.int64)


@dataclass
class TopologicalMap:
    """Nodes (``M``) with latents, poses and their frame; directed weighted edges (``E``)."""

    latents: torch.Tensor  # float32 [M, D]
    frames: np.ndarray  # int64 [M], global frame index in the dataset
    trajectory: np.ndarray  # int64 [M], trajectory position in the dataset
    odom: np.ndarray  # float32 [M, 3], odometry pose (per trajectory frame)
    gt_pose: np.ndarray | None  # float32 [M, 3], ground truth: for plots and evaluation only
    edges: np.ndarray  # int64 [E, 2], (i, j)
    weights: np.ndarray  # float32 [E], -V(z_i, z_j) >= 0
    rgb: np.ndarray | None = None  # uint8 [M, H, W, 3], node images (visualizer, goal lookup)
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def num_nodes(self) -> int:
        return len(self.frames)

    def graph(self) -> sp.csr_matrix:
        """Sparse ``[M, M]`` adjacency with edge weights (the smallest weight if repeated)."""
        m = self.num_nodes
        g = sp.coo_matrix((np.maximum(self.weights, 1e-3), (self.edges[:, 0], self.edges[:, 1])), shape=(m, m))
        return g.tocsr()

    def neighbours(self) -> list[np.ndarray]:
        g = self.graph()
        gt = g.T.tocsr()
        return [np.union1d(g.indices[g.indptr[i]:g.indptr[i + 1]], gt.indices[gt.indptr[i]:gt.indptr[i + 1]])
                for i in range(self.num_nodes)]

    # -- files -----------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with h5py.File(tmp, "w") as f:
            f.attrs["format_version"] = MAP_FORMAT_VERSION
            for key, value in self.attrs.items():
                f.attrs[key] = value
            f["latents"] = self.latents.numpy()
            f["frames"], f["trajectory"], f["odom"] = self.frames, self.trajectory, self.odom
            f["edges"], f["weights"] = self.edges, self.weights
            if self.gt_pose is not None:
                f["gt_pose"] = self.gt_pose
            if self.rgb is not None:
                f.create_dataset("rgb", data=self.rgb, compression="gzip", chunks=(min(64, len(self.rgb)),
                                                                                   *self.rgb.shape[1:]))
        tmp.replace(path)  # a map file is complete or absent

    @classmethod
    def load(cls, path: str | Path) -> TopologicalMap:
        path = Path(path)
        if not path.is_file():
            raise MapError(f"map {path} does not exist; build one with `scaleframe map`")
        if not h5py.is_hdf5(path):
            raise MapError(f"{path} is not a map file (not HDF5); build one with `scaleframe map`")
        try:
            with h5py.File(path, "r") as f:
                if f.attrs.get("format_version") != MAP_FORMAT_VERSION:
                    raise MapError(f"{path} is not a scaleframe map of format {MAP_FORMAT_VERSION}")
                missing = [k for k in ("latents", "frames", "trajectory", "odom", "edges", "weights") if k not in f]
                if missing:
                    raise MapError(f"map {path} has no '{missing[0]}'; build it again with `scaleframe map`")
                attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
                return cls(torch.from_numpy(f["latents"][()]), f["frames"][()], f["trajectory"][()],
                           f["odom"][()], f["gt_pose"][()] if "gt_pose" in f else None, f["edges"][()],
                           f["weights"][()], f["rgb"][()] if "rgb" in f else None, attrs)
        except OSError as exc:
            raise MapError(f"map {path} cannot be read ({exc}); build it again") from None


@torch.no_grad()
def pairwise_values(model: DeployedModel, latents: torch.Tensor, pairs: np.ndarray, batch: int) -> np.ndarray:
    """V(z_i, z_j) for each row (i, j) of ``pairs``, in batches."""
    out = np.empty(len(pairs), np.float32)
    for s in range(0, len(pairs), batch):
        p = torch.from_numpy(pairs[s:s + batch])
        out[s:s + batch] = model.value(latents[p[:, 0]], latents[p[:, 1]]).numpy()
    return out


def map_quality(tmap: TopologicalMap, far_m: float = 5.0, goals: int = 64, seed: int = 0) -> dict[str, float]:
    """What a map is worth for routing: the share of ordered node pairs joined by a route (sampled
    goals), and with ground truth the share of edges that join places more than ``far_m`` apart
    (wormholes: V mistook one place for another) and their median length."""
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(seed)
    targets = rng.choice(tmap.num_nodes, size=min(goals, tmap.num_nodes), replace=False)
    to_goal = dijkstra(tmap.graph().T.tocsr(), indices=targets)  # from every node to each goal
    out = {"routable_share": float(np.isfinite(to_goal).mean())}
    if tmap.gt_pose is not None and len(tmap.edges):
        length = np.linalg.norm(tmap.gt_pose[tmap.edges[:, 0], :2] - tmap.gt_pose[tmap.edges[:, 1], :2], axis=1)
        out["wormhole_share"] = float(np.mean(length > far_m))
        out["median_edge_m"] = float(np.median(length))
    return out


def sequence_support(model: DeployedModel, latents: torch.Tensor, traj: np.ndarray, pairs: np.ndarray,
                     config: MapConfig) -> np.ndarray:
    """Median of V(z_{i+k}, z_{j+k}) over k = -s..s, k != 0, for each pair (i, j): how well the
    sequences around i and j match. Offsets that leave either node's trajectory are skipped; a
    pair with fewer than ``config.sequence`` usable offsets gets -inf (too little evidence)."""
    m = len(latents)
    offsets = [k for k in range(-config.sequence, config.sequence + 1) if k != 0]
    values = np.full((len(pairs), len(offsets)), np.nan, np.float32)
    for c, k in enumerate(offsets):
        a, b = pairs[:, 0] + k, pairs[:, 1] + k
        ok = (a >= 0) & (a < m) & (b >= 0) & (b < m)
        a, b = np.clip(a, 0, m - 1), np.clip(b, 0, m - 1)
        ok &= (traj[a] == traj[pairs[:, 0]]) & (traj[b] == traj[pairs[:, 1]])
        if ok.any():
            values[ok, c] = pairwise_values(model, latents, np.stack([a[ok], b[ok]], 1), config.batch)
    enough = np.sum(~np.isnan(values), 1) >= config.sequence
    out = np.full(len(pairs), -np.inf, np.float32)
    if enough.any():
        out[enough] = np.nanmedian(values[enough], 1)
    return out


@torch.no_grad()
def latent_neighbours(latents: torch.Tensor, k: int, chunk: int = 2048) -> np.ndarray:
    """``[M, k]`` indices of each node's k nearest other nodes in latent space (exact)."""
    m = len(latents)
    k = min(k, m - 1)
    if k <= 0:
        return np.zeros((m, 0), np.int64)
    out = np.empty((m, k), np.int64)
    for s in range(0, m, chunk):
        d = torch.cdist(latents[s:s + chunk], latents)
        d[torch.arange(len(d)), torch.arange(s, s + len(d))] = float("inf")
        out[s:s + chunk] = d.topk(k, largest=False).indices.numpy()
    return out


def build_map(dataset: OfflineDataset, model: DeployedModel, config: MapConfig, with_rgb: bool = True,
              gt_pose: np.ndarray | None = None, attrs: dict[str, Any] | None = None) -> TopologicalMap:
    """Select nodes, encode them, and connect them by V (see the module docstring)."""
    nodes = select_nodes(dataset.odom, dataset.traj_start, dataset.traj_length, config)
    if len(nodes) < 2:
        raise DatasetError(f"the dataset gives only {len(nodes)} map node(s); collect more data")
    latents = torch.cat([model.encode(dataset.rgb[nodes[s:s + 512]]) for s in range(0, len(nodes), 512)])
    traj = dataset.traj_id[nodes]

    # candidate pairs: trajectory successors (both ways) and latent nearest neighbours
    along = np.flatnonzero(traj[1:] == traj[:-1])
    seq = np.stack([along, along + 1], 1)
    # a trajectory edge across the frame whose action collided is not an edge
    crossed = np.array([dataset.collisions[nodes[i]:nodes[i + 1]].any() for i in along], bool)
    seq = seq[~crossed] if len(crossed) else seq
    knn = latent_neighbours(latents, config.candidates)
    near = np.stack([np.repeat(np.arange(len(nodes)), knn.shape[1]), knn.reshape(-1)], 1)
    candidates = np.unique(np.concatenate([seq, seq[:, ::-1], near]), axis=0)
    candidates = candidates[candidates[:, 0] != candidates[:, 1]]

    v_ij = pairwise_values(model, latents, candidates, config.batch)
    v_ji = pairwise_values(model, latents, candidates[:, ::-1].copy(), config.batch)
    seq_set = {(int(a), int(b)) for a, b in seq}
    is_seq = np.array([(int(a), int(b)) in seq_set for a, b in candidates], bool)
    keep = (v_ij >= config.v_edge) | is_seq
    keep &= ~((v_ij < config.prune_below) & (v_ji < config.prune_below))  # V doubts it both ways
    if config.sequence > 0:
        check = np.flatnonzero(keep & ~is_seq)
        keep[check] = sequence_support(model, latents, traj, candidates[check], config) >= config.v_edge
    edges = candidates[keep]
    weights = np.maximum(-v_ij[keep], 0.0).astype(np.float32)
    return TopologicalMap(
        latents=latents, frames=nodes, trajectory=traj.astype(np.int64), odom=dataset.odom[nodes],
        gt_pose=None if gt_pose is None else gt_pose[nodes].astype(np.float32), edges=edges.astype(np.int64),
        weights=weights, rgb=dataset.rgb[nodes] if with_rgb else None,
        attrs={**(attrs or {}), "dataset_fingerprint": dataset.fingerprint(), "v_edge": config.v_edge,
               "nodes": len(nodes), "edges": len(edges)})
