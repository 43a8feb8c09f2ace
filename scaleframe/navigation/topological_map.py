"""The topological map: nodes are dataset frames, edges are what the robot can drive.

Nodes are kept along each trajectory whenever the robot moved >= 1 m or turned >= 0.5 rad by
odometry since the last kept node; a recording's nodes (a long drive written in chunks,
``OfflineDataset.traj_recording``) are consecutive, its chunks in order, so its odometry runs along
them. Edges are of two kinds (``kinds``):

- **steps** (0): consecutive nodes of a recording, forward in time only (no reverse edge unless a
  reverse traversal was driven: that one is another stretch's step, joined by a cross edge), on
  from one chunk to the next where it goes straight on (``traj_continues``), none across a
  collision. Cost: the odometry length driven plus ``turn_cost_m_per_rad`` per radian turned.
- **cross edges** (1), both ways, between nodes of different recordings (or of one recording
  passing a place again) where the match is *verified*, as loop closures are in SLAM, not taken
  from one score: the place matches (V(z_i, z_j) and V(z_j, z_i) >= ``v_edge``), the ``sequence``
  nodes before and/or after i and j match pairwise in order (V(z_{i+k}, z_{j+k}) >= ``v_sequence``)
  and their odometry agrees with the matched relative motion (the pose of i+k seen from i against
  that of j+k seen from j, within ``odometry_tolerance_m`` / ``_rad``). Places that look alike
  (perceptual aliasing: grass, trees and paving repeat) pass the first test; straight stretches of
  path that look alike pass the sequence and odometry tests too, and such a stretch agrees with
  itself, so the verified matches are then **chosen for global consistency**
  (:mod:`scaleframe.navigation.loop_closure`: one hypothesis per stretch, PCM's pairwise test
  through the recordings' odometry, cycles through three recordings) and the pose graph of the
  odometry and the chosen matches is solved robustly (:mod:`scaleframe.navigation.pose_graph`,
  GNC in gtsam), which rejects what the whole graph still disagrees with and whatever it puts
  more than ``metric_reject_m`` apart. Cost: ``cross_cost_m`` plus ``doubt_m_per_step`` for every
  step of -V at the place match.
- **the pose graph's** (``metric_gate_m`` > 0, the default): nodes the solved graph puts within
  ``metric_gate_m`` of each other, facing within ``metric_heading_rad``, are matched from one frame
  (place similarity >= ``metric_place``). No sequence verifies a robot that turned on the spot (its
  neighbours are the same place at other headings) or two recordings that meet at a junction and
  part, and without these a route must drive on to where some recording happened to pass the same
  way. Cost as above.

Costs are metres of driving, so a route is the shortest drive the data vouches for. Candidate pairs
come from each node's nearest neighbours in latent space (O(M k) value evaluations, not O(M^2)).
The place recognizer proposes them: each node's ``CANDIDATES`` most similar nodes by place
descriptor (the bundle's, on the node images); V verifies every proposal and sets its doubt.

Maps of format 1 (edges wherever V vouched, costs -V in steps) still load and route.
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

MAP_FORMAT_VERSION = 2
#: formats this version reads (1: V-threshold edges with -V costs in steps)
READABLE_FORMATS = (1, 2)
#: the nodes each node proposes as cross edges: its most similar by place descriptor
CANDIDATES = 48
STEP, CROSS = 0, 1  # edge kinds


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
    weights: np.ndarray  # float32 [E], the cost of driving the edge (format 2: m; format 1: -V in steps)
    rgb: np.ndarray | None = None  # uint8 [M, H, W, 3], node images (visualizer, goal lookup)
    attrs: dict[str, Any] = field(default_factory=dict)
    kinds: np.ndarray | None = None  # uint8 [E], STEP or CROSS (None: a format-1 map)
    # float32 [M, 3], the pose graph's poses of the nodes in one metric frame per connected part
    # (scaleframe.navigation.pose_graph; None: a map built without it)
    metric_pose: np.ndarray | None = None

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
            arrays = {"latents": self.latents.numpy(), "frames": self.frames, "trajectory": self.trajectory,
                      "odom": self.odom, "edges": self.edges, "kinds": self.kinds,
                      # costs in float16 where that loses nothing a map built by this version holds
                      "weights": self.weights.astype(np.float16) if _exact_in_half(self.weights) else self.weights,
                      "gt_pose": self.gt_pose, "metric_pose": self.metric_pose}
            for key, value in arrays.items():
                if value is not None and len(value):
                    # byte shuffle + gzip: the edges and indices shrink tenfold, the latents by 14 %
                    f.create_dataset(key, data=value, compression="gzip", compression_opts=9, shuffle=True)
                elif value is not None:
                    f[key] = value
            if self.rgb is not None:
                # the node images are most of a map's size: the strongest gzip (1 MB less on the garden)
                f.create_dataset("rgb", data=self.rgb, compression="gzip", compression_opts=9,
                                 chunks=(min(64, len(self.rgb)), *self.rgb.shape[1:]))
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
                if f.attrs.get("format_version") not in READABLE_FORMATS:
                    raise MapError(f"{path} is not a scaleframe map of format "
                                   f"{' or '.join(map(str, READABLE_FORMATS))}; build it again with `scaleframe map`")
                missing = [k for k in ("latents", "frames", "trajectory", "odom", "edges", "weights") if k not in f]
                if missing:
                    raise MapError(f"map {path} has no '{missing[0]}'; build it again with `scaleframe map`")
                attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
                return cls(torch.from_numpy(f["latents"][()]), f["frames"][()], f["trajectory"][()],
                           f["odom"][()], f["gt_pose"][()] if "gt_pose" in f else None, f["edges"][()],
                           f["weights"][()].astype(np.float32), f["rgb"][()] if "rgb" in f else None, attrs,
                           f["kinds"][()] if "kinds" in f else None,
                           f["metric_pose"][()] if "metric_pose" in f else None)
        except OSError as exc:
            raise MapError(f"map {path} cannot be read ({exc}); build it again") from None


def _exact_in_half(values: np.ndarray) -> bool:
    """Whether float16 holds ``values`` exactly (finite and within its range)."""
    v = np.asarray(values)
    with np.errstate(over="ignore"):
        return bool(np.all(np.isfinite(v)) and np.array_equal(v.astype(np.float16).astype(v.dtype), v))


@torch.no_grad()
def pairwise_values(model: DeployedModel, latents: torch.Tensor, pairs: np.ndarray, batch: int) -> np.ndarray:
    """V(z_i, z_j) for each row (i, j) of ``pairs``, in batches."""
    out = np.empty(len(pairs), np.float32)
    for s in range(0, len(pairs), batch):
        p = torch.from_numpy(pairs[s:s + batch])
        out[s:s + batch] = model.value(latents[p[:, 0]], latents[p[:, 1]]).numpy()
    return out


def _nearest_others(scores: Any, m: int, k: int, chunk: int = 2048) -> np.ndarray:
    """``[M, k]`` indices of each node's k best other nodes; ``scores(s, e)``: rows s..e of an
    ``[M, M]`` score (higher is nearer)."""
    k = min(k, m - 1)
    if k <= 0:
        return np.zeros((m, 0), np.int64)
    out = np.empty((m, k), np.int64)
    for s in range(0, m, chunk):
        score = scores(s, min(s + chunk, m))
        score[torch.arange(len(score)), torch.arange(s, s + len(score))] = -float("inf")
        out[s:s + chunk] = score.topk(k).indices.numpy()
    return out


@torch.no_grad()
def _relative(odom: np.ndarray, frm: np.ndarray, to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of ``to`` seen from ``frm`` (odometry of one trajectory): (x, y) ``[N, 2]``, yaw ``[N]``."""
    d = odom[to, :2] - odom[frm, :2]
    c, s = np.cos(odom[frm, 2]), np.sin(odom[frm, 2])
    xy = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)
    return xy, np.angle(np.exp(1j * (odom[to, 2] - odom[frm, 2])))


@torch.no_grad()
def place_neighbours(descriptors: torch.Tensor, k: int, chunk: int = 2048) -> np.ndarray:
    """``[M, k]`` indices of each node's k most similar other nodes by place descriptor (exact)."""
    return _nearest_others(lambda s, e: descriptors[s:e] @ descriptors.T, len(descriptors), k, chunk)


def pairwise_similarity(descriptors: torch.Tensor, pairs: np.ndarray) -> np.ndarray:
    """The place similarity of each row (i, j) of ``pairs``."""
    p = torch.from_numpy(np.asarray(pairs, np.int64))
    return (descriptors[p[:, 0]] * descriptors[p[:, 1]]).sum(1).numpy()


def verify_matches(model: DeployedModel, latents: torch.Tensor, traj: np.ndarray, odom: np.ndarray,
                   pairs: np.ndarray, config: MapConfig) -> np.ndarray:
    """Which place matches ``pairs`` [N, 2] (node i, node j) are verified by their sequences (see the
    module docstring): bool [N]. A side (the ``sequence`` nodes before, or after) counts only when
    every offset stays on both nodes' trajectories, every pair matches by V (>= ``v_sequence``),
    and the relative motion agrees by odometry; one side is enough (trajectories that merge or part
    at the place)."""
    m, s = len(latents), config.sequence
    sides = []
    for offsets in (range(-s, 0), range(1, s + 1)):
        ok = np.ones(len(pairs), bool)
        for k in offsets:
            a, b = pairs[:, 0] + k, pairs[:, 1] + k
            ok &= (a >= 0) & (a < m) & (b >= 0) & (b < m)
            a, b = np.clip(a, 0, m - 1), np.clip(b, 0, m - 1)
            ok &= (traj[a] == traj[pairs[:, 0]]) & (traj[b] == traj[pairs[:, 1]])
            xy_a, yaw_a = _relative(odom, pairs[:, 0], a)
            xy_b, yaw_b = _relative(odom, pairs[:, 1], b)
            ok &= np.linalg.norm(xy_a - xy_b, axis=1) <= config.odometry_tolerance_m
            ok &= np.abs(np.angle(np.exp(1j * (yaw_a - yaw_b)))) <= config.odometry_tolerance_rad
            if ok.any():  # V only where the cheaper tests still pass
                ok[ok] = pairwise_values(model, latents, np.stack([a[ok], b[ok]], 1), config.batch) >= config.v_sequence
        sides.append(ok)
    return sides[0] | sides[1]


def metric_matches(model: DeployedModel, latents: torch.Tensor, recording: np.ndarray, pose: np.ndarray,
                   component: np.ndarray, matches: np.ndarray, config: MapConfig,
                   descriptors: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """The single-frame matches the solved pose graph confirms (see ``MapConfig.metric_gate_m``):
    node pairs it puts within ``metric_gate_m`` of each other in one part, facing within
    ``metric_heading_rad``, that are not the loop closures ``matches`` already, and whose place
    matches; ``(pairs [K, 2], V at the match [K])``."""
    from scipy.spatial import cKDTree

    near = cKDTree(pose[:, :2]).query_pairs(config.metric_gate_m, output_type="ndarray").reshape(-1, 2)
    near = np.sort(near, 1)
    near = near[(component[near[:, 0]] == component[near[:, 1]])
                & (np.abs(np.angle(np.exp(1j * (pose[near[:, 0], 2] - pose[near[:, 1], 2]))))
                   <= config.metric_heading_rad)
                & ((recording[near[:, 0]] != recording[near[:, 1]])
                   | (np.abs(near[:, 0] - near[:, 1]) > 2 * config.sequence))]
    if len(matches) and len(near):  # the verified ones are in already
        m, verified = len(recording), np.sort(matches, 1)
        near = near[~np.isin(near[:, 0] * m + near[:, 1], verified[:, 0] * m + verified[:, 1])]
    if len(near):
        near = near[pairwise_similarity(descriptors, near) >= config.metric_place]
    v_new = np.zeros(0)
    if len(near):
        v_ij = pairwise_values(model, latents, near, config.batch)
        v_ji = pairwise_values(model, latents, near[:, ::-1].copy(), config.batch)
        v_new = np.minimum(v_ij, v_ji)
    return near.astype(np.int64).reshape(-1, 2), v_new


def recording_order(dataset: OfflineDataset, nodes: np.ndarray) -> np.ndarray:
    """``nodes`` (global frame indices) reordered so that each recording's nodes are consecutive,
    its chunks in order: a recording's odometry then runs along consecutive nodes."""
    traj = dataset.traj_id[nodes]
    return nodes[np.lexsort((nodes, dataset.traj_chunk[traj], dataset.traj_recording[traj]))]


def along_recording(dataset: OfflineDataset) -> tuple[np.ndarray, np.ndarray]:
    """Metres driven and radians turned along its recording, by odometry, up to each frame
    (``[N]`` each): within a chunk its own path, across a chunk boundary the odometry step between
    its last frame and the next chunk's first."""
    odom = dataset.odom.astype(np.float64)
    moved = np.r_[0.0, np.linalg.norm(np.diff(odom[:, :2], axis=0), axis=1)]
    turned = np.r_[0.0, np.abs(np.angle(np.exp(1j * np.diff(odom[:, 2]))))]
    metres, radians = np.zeros(len(odom)), np.zeros(len(odom))
    end: dict[int, tuple[float, float, int]] = {}  # recording -> (metres, radians so far, its last frame)
    for t in np.lexsort((dataset.traj_chunk, dataset.traj_recording)).tolist():
        start, length, rec = int(dataset.traj_start[t]), int(dataset.traj_length[t]), int(dataset.traj_recording[t])
        m0, r0, last = end.get(rec, (0.0, 0.0, -1))
        step_m, step_rad = moved[start:start + length].copy(), turned[start:start + length].copy()
        step_m[0] = float(np.linalg.norm(odom[start, :2] - odom[last, :2])) if last >= 0 else 0.0
        step_rad[0] = abs(float(np.angle(np.exp(1j * (odom[start, 2] - odom[last, 2]))))) if last >= 0 else 0.0
        metres[start:start + length] = m0 + np.cumsum(step_m)
        radians[start:start + length] = r0 + np.cumsum(step_rad)
        end[rec] = (float(metres[start + length - 1]), float(radians[start + length - 1]), start + length - 1)
    return metres, radians


def step_costs(metres: np.ndarray, radians: np.ndarray, nodes: np.ndarray, steps: np.ndarray,
               config: MapConfig) -> np.ndarray:
    """Metres of driving of each step (node i -> i + 1 of one recording): the odometry path length
    between its frames plus ``turn_cost_m_per_rad`` per radian turned (``metres``, ``radians``:
    :func:`along_recording` per frame)."""
    a, b = nodes[steps[:, 0]], nodes[steps[:, 1]]
    return (metres[b] - metres[a] + config.turn_cost_m_per_rad * (radians[b] - radians[a])).astype(np.float32)


def build_map(dataset: OfflineDataset, model: DeployedModel, config: MapConfig, with_rgb: bool = True,
              gt_pose: np.ndarray | None = None, attrs: dict[str, Any] | None = None) -> TopologicalMap:
    """Select nodes, encode them, and join them by driven steps and the loop closures chosen for
    global consistency (module docstring)."""
    from scaleframe.navigation.loop_closure import OdometryNoise, select_closures
    from scaleframe.navigation.pose_graph import solve

    nodes = select_nodes(dataset.odom, dataset.traj_start, dataset.traj_length, config)
    if len(nodes) < 2:
        raise DatasetError(f"the dataset gives only {len(nodes)} map node(s); collect more data")
    nodes = recording_order(dataset, nodes)
    latents = torch.cat([model.encode(dataset.rgb[nodes[s:s + 512]]) for s in range(0, len(nodes), 512)])
    traj = dataset.traj_id[nodes]
    recording = dataset.traj_recording[traj]
    odom = dataset.odom[nodes].astype(np.float64)
    metres, radians = along_recording(dataset)

    # odometry links: consecutive nodes of one recording, across its chunks (one continuous drive)
    along = np.flatnonzero(recording[1:] == recording[:-1])
    links = np.stack([along, along + 1], 1)
    # steps: the links the robot drove forward; none across the frame whose action collided, none
    # from one chunk to the next unless the next goes straight on from it
    same_traj = traj[links[:, 0]] == traj[links[:, 1]]
    joined = same_traj | dataset.traj_continues[traj[links[:, 1]]]
    ends = dataset.traj_start + dataset.traj_length
    crossed = np.array([dataset.collisions[nodes[i]:nodes[i + 1] if same_traj[k] else ends[traj[i]]].any()
                        for k, i in enumerate(along.tolist())], bool)
    steps = links[joined & ~crossed] if len(links) else links
    step_m = step_costs(metres, radians, nodes, steps, config)

    # cross edges: the most similar nodes by place descriptor that are not the same stretch of one
    # recording ...
    if model.place is None:
        raise MapError("building a map needs a bundle with a place recognizer (it proposes the cross edges); "
                       "add one with `scaleframe train --stage 5 --resume`")
    descriptors = torch.cat([model.describe(dataset.rgb[nodes[s:s + 512]]) for s in range(0, len(nodes), 512)])
    knn = place_neighbours(descriptors, CANDIDATES)
    near = np.stack([np.repeat(np.arange(len(nodes)), knn.shape[1]), knn.reshape(-1)], 1)
    near = np.unique(np.sort(near, 1), axis=0)
    near = near[(recording[near[:, 0]] != recording[near[:, 1]])
                | (np.abs(near[:, 0] - near[:, 1]) > 2 * config.sequence)]
    # ... whose place matches both ways by V ...
    v_ij = pairwise_values(model, latents, near, config.batch)
    v_ji = pairwise_values(model, latents, near[:, ::-1].copy(), config.batch)
    place = (v_ij >= config.v_edge) & (v_ji >= config.v_edge)
    near, v_place = near[place], np.minimum(v_ij, v_ji)[place]
    # ... whose sequences and odometry agree ...
    verified = verify_matches(model, latents, recording, odom, near, config) if len(near) else np.zeros(0, bool)
    near, v_place = near[verified], v_place[verified]
    n_verified = len(near)
    # ... and that are consistent with the rest of the data: one hypothesis per matched stretch,
    # tested pairwise and around cycles through the odometry, then the pose graph's robust solve
    order = np.arange(len(nodes)) - np.searchsorted(recording, recording, side="left")  # recordings sorted
    noise = OdometryNoise(xy_m=config.odometry_sigma_m, xy_per_m=config.odometry_sigma_per_m,
                          yaw_rad=config.odometry_sigma_rad, yaw_per_m=config.odometry_sigma_rad_per_m)
    chosen = select_closures(near, recording, order, metres[nodes], odom, noise, config.consistency_chi2,
                             config.stretch_gap)
    near, v_place = near[chosen.keep], v_place[chosen.keep]
    # a closure within one recording is tested against that recording's odometry alone, whose
    # drift allows look-alikes far along it: with closures between recordings (each tested against
    # the others), those are solved first and one within a recording must agree with their graph
    between = recording[near[:, 0]] != recording[near[:, 1]]
    rejected_within = 0
    if between.any() and not between.all():
        trusted = solve(odom, links, near[between])
        apart = np.linalg.norm(trusted.pose[near[:, 0], :2] - trusted.pose[near[:, 1], :2], axis=1)
        agree = between | (apart <= config.metric_reject_m)
        rejected_within = int((~agree).sum())
        near, v_place = near[agree], v_place[agree]
    solution = solve(odom, links, near)
    metric_pose, component = solution.pose, solution.component
    inlier = solution.inlier.copy()
    if len(near):  # and none the solved graph still puts apart
        apart = np.linalg.norm(metric_pose[near[:, 0], :2] - metric_pose[near[:, 1], :2], axis=1)
        inlier &= apart <= config.metric_reject_m
    rejected_solve = int((~inlier).sum()) + rejected_within
    near, v_place = near[inlier], v_place[inlier]
    if (inlier != solution.inlier).any():  # solved again without those it still put apart
        solution = solve(odom, links, near)
        metric_pose, component = solution.pose, solution.component
    n_kept = len(near)
    # ... and, where the solved graph puts two nodes within metric_gate_m, single-frame matches
    if config.metric_gate_m > 0:
        extra, v_extra = metric_matches(model, latents, recording, metric_pose, component, near, config,
                                        descriptors)
        near, v_place = np.concatenate([near, extra]).reshape(-1, 2), np.concatenate([v_place, v_extra])
    # doubt: how far V is from sure at the place
    cross_m = (config.cross_cost_m + config.doubt_m_per_step * np.maximum(-v_place, 0.0)).astype(np.float32)

    edges = np.concatenate([steps, near, near[:, ::-1]]).astype(np.int64).reshape(-1, 2)
    weights = np.concatenate([step_m, cross_m, cross_m]).astype(np.float32)
    kinds = np.r_[np.full(len(steps), STEP), np.full(2 * len(near), CROSS)].astype(np.uint8)
    order_e = np.lexsort((edges[:, 1], edges[:, 0]))  # by node: the file's edges compress 2.3 times better
    # costs to float16's precision (3 significant digits: a millimetre on a metre), as the file keeps them
    edges, weights, kinds = edges[order_e], weights[order_e].astype(np.float16).astype(np.float32), kinds[order_e]
    return TopologicalMap(
        latents=latents, frames=nodes, trajectory=traj.astype(np.int64), odom=dataset.odom[nodes],
        gt_pose=None if gt_pose is None else gt_pose[nodes].astype(np.float32), edges=edges,
        weights=weights, rgb=dataset.rgb[nodes] if with_rgb else None, kinds=kinds,
        metric_pose=metric_pose.astype(np.float32),
        attrs={**(attrs or {}), "dataset_fingerprint": dataset.fingerprint(), "v_edge": config.v_edge,
               "nodes": len(nodes), "edges": len(edges), "cost_unit": "m",
               "recordings": int(len(np.unique(recording))), "closures_verified": n_verified,
               "closures_hypotheses": chosen.hypotheses, "closures_rejected_odometry": chosen.rejected_unary,
               "closures_rejected_pairwise": chosen.rejected_pairwise,
               "closures_rejected_cycles": chosen.rejected_cycles, "closures_rejected_solve": rejected_solve,
               "closures_kept": n_kept})


# ------------------------------------------------------------------------------------------------
# What a map is worth for routing (``scaleframe map info``)
# ------------------------------------------------------------------------------------------------

#: an edge joining places farther apart than this by ground truth is a wormhole (m)
FAR_M = 5.0


def edge_lengths(tmap: TopologicalMap) -> np.ndarray:
    """Ground-truth distance (m) between the ends of every edge."""
    assert tmap.gt_pose is not None
    return np.linalg.norm(tmap.gt_pose[tmap.edges[:, 0], :2] - tmap.gt_pose[tmap.edges[:, 1], :2], axis=1)


def route_hops(tmap: TopologicalMap, route: Any) -> np.ndarray:
    """Ground-truth length (m) of each hop of ``route`` (node ids in order): ``[len(route) - 1]``."""
    assert tmap.gt_pose is not None
    xy = np.asarray(tmap.gt_pose, np.float64)[np.asarray(route, np.int64), :2]
    return np.linalg.norm(np.diff(xy, axis=0), axis=1) if len(xy) > 1 else np.zeros(0)


def truth_graph(tmap: TopologicalMap, place_m: float = 1.0, heading_rad: float = 0.5) -> sp.csr_matrix:
    """The drivable graph ground truth knows of the same nodes: the trajectory steps, and both ways
    between nodes within ``place_m`` and ``heading_rad`` of each other (the same place, the same way)."""
    from scipy.spatial import cKDTree

    assert tmap.gt_pose is not None
    m, gt = tmap.num_nodes, tmap.gt_pose.astype(np.float64)
    same = np.flatnonzero(tmap.trajectory[1:] == tmap.trajectory[:-1])
    pairs = cKDTree(gt[:, :2]).query_pairs(place_m, output_type="ndarray").reshape(-1, 2)
    pairs = pairs[np.abs(np.angle(np.exp(1j * (gt[pairs[:, 0], 2] - gt[pairs[:, 1], 2])))) <= heading_rad]
    e = np.concatenate([np.stack([same, same + 1], 1), pairs, pairs[:, ::-1]])
    return sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m, m)).tocsr()


def map_quality(tmap: TopologicalMap, far_m: float = FAR_M, goals: int = 64, seed: int = 0) -> dict[str, float]:
    """What a map is worth for routing, on ``goals`` sampled goal nodes: the share of ordered node
    pairs joined by a route; with ground truth, the share of edges joining places more than
    ``far_m`` apart (wormholes), their median length, and the share of the pairs ground truth can
    drive (:func:`truth_graph`) that the map routes."""
    from scipy.sparse.csgraph import dijkstra

    rng = np.random.default_rng(seed)
    targets = rng.choice(tmap.num_nodes, size=min(goals, tmap.num_nodes), replace=False)
    routable = np.isfinite(dijkstra(tmap.graph().T.tocsr(), indices=targets))  # every node to each goal
    out = {"routable_share": float(routable.mean())}
    if tmap.gt_pose is not None and len(tmap.edges):
        length = edge_lengths(tmap)
        out["wormhole_share"] = float(np.mean(length > far_m))
        out["median_edge_m"] = float(np.median(length))
        truth = np.isfinite(dijkstra(truth_graph(tmap).T.tocsr(), indices=targets, unweighted=True))
        out["truth_connected_share"] = float(truth.mean())
        out["routable_of_truth_connected"] = float((routable & truth).sum() / max(int(truth.sum()), 1))
    return out
