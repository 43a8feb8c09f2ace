"""The map's nodes placed in one metric frame: a 2-D pose graph over odometry and verified matches.

Each trajectory's odometry is good over metres and drifts over a trajectory (a few per cent of the
distance); verified cross edges say "these two nodes are at the same place, facing the same way".
Solving for one pose per node that agrees with both, in the least-squares sense with a robust
(Cauchy) weight on the cross edges, gives every node a position in one frame per connected part of
the map, as a pose-graph SLAM back end does. The map builder uses it to confirm single-frame matches
that no sequence can verify (a robot turning on the spot, a junction where two trajectories meet
and part): such a match is kept only where the graph already puts its two nodes within a few
metres of each other, so a look-alike place tens or hundreds of metres away stays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.sparse.linalg import spsolve

#: a step between consecutive route nodes longer than any edge leaves the pose graph's frame (m):
#: the map's parts that no edge joins each have a frame of their own
FRAME_JUMP_M = 5.0


def in_first_frame(poses: np.ndarray) -> int:
    """How many of consecutive poses ``[K, 3]`` (a route's nodes) lie in the first one's frame of
    the pose graph: all up to the first hop longer than :data:`FRAME_JUMP_M`."""
    jump = np.flatnonzero(np.hypot(*np.diff(np.asarray(poses)[:, :2], axis=0).T) > FRAME_JUMP_M)
    return len(poses) if len(jump) == 0 else int(jump[0]) + 1


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Poses ``b`` (``[3]`` or ``[N, 3]``) given in the frame of pose ``a`` -> in ``a``'s parent frame."""
    b = np.asarray(b, np.float64)
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.stack([a[0] + c * b[..., 0] - s * b[..., 1], a[1] + s * b[..., 0] + c * b[..., 1],
                     wrap(a[2] + b[..., 2])], -1)


def compose_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a ∘ b`` of ``[N, 3]`` poses: each of ``a`` moved by its own ``b`` (given in its frame)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1],
                     wrap(a[:, 2] + b[:, 2])], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """The pose whose composition with ``a`` is the identity."""
    c, s = np.cos(a[2]), np.sin(a[2])
    return np.array([-(c * a[0] + s * a[1]), -(-s * a[0] + c * a[1]), -a[2]])


def relative_pose(pose: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose of node ``b`` seen from node ``a`` (``pose`` [M, 3] x, y, yaw): ``[N, 3]``."""
    d = pose[b, :2] - pose[a, :2]
    c, s = np.cos(pose[a, 2]), np.sin(pose[a, 2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap(pose[b, 2] - pose[a, 2])], 1)


@dataclass(frozen=True)
class PoseGraphConfig:
    """Noise of the constraints (standard deviations) and the solver's settings."""

    step_xy_m: float = 0.05  # a step's odometry: this plus step_xy_per_m of its length
    step_xy_per_m: float = 0.03
    step_yaw_rad: float = 0.01  # ... and this plus step_yaw_per_rad of its turn
    step_yaw_per_rad: float = 0.03
    match_xy_m: float = 0.7  # a verified match: the same place within about this ...
    match_yaw_rad: float = 0.25  # ... facing the same way within about this
    cauchy_m: float = 2.0  # a match whose residual is far beyond this weighs little
    iterations: int = 10


def embed(odom: np.ndarray, steps: np.ndarray, matches: np.ndarray,
          config: PoseGraphConfig = PoseGraphConfig()) -> tuple[np.ndarray, np.ndarray]:
    """One pose per node (``odom`` [M, 3], each trajectory's own odometry at its nodes) from the
    trajectory ``steps`` [S, 2] and the verified ``matches`` [C, 2] (same place, same heading):
    ``(pose [M, 3], component [M])``, poses in one frame per connected component (its first node
    in breadth-first order at the origin)."""
    m = len(odom)
    steps = np.asarray(steps, np.int64).reshape(-1, 2)
    matches = np.asarray(matches, np.int64).reshape(-1, 2)
    a = np.concatenate([steps[:, 0], matches[:, 0]])
    b = np.concatenate([steps[:, 1], matches[:, 1]])
    z = np.concatenate([relative_pose(np.asarray(odom, np.float64), steps[:, 0], steps[:, 1]),
                        np.zeros((len(matches), 3))])
    n_steps = len(steps)
    step_len = np.linalg.norm(z[:n_steps, :2], axis=1)
    sigma = np.concatenate([
        np.stack([config.step_xy_m + config.step_xy_per_m * step_len] * 2
                 + [config.step_yaw_rad + config.step_yaw_per_rad * np.abs(z[:n_steps, 2])], 1),
        np.tile([config.match_xy_m, config.match_xy_m, config.match_yaw_rad], (len(matches), 1))])
    pose = _initial(m, a, b, z)
    graph = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m))
    _, component = connected_components(graph, directed=False)
    robust = np.ones(len(a))
    for _ in range(config.iterations):
        r = _residual(pose, a, b, z)
        if len(matches):
            dist = np.linalg.norm(r[n_steps:, :2], axis=1)
            robust[n_steps:] = 1.0 / (1.0 + (dist / config.cauchy_m) ** 2)
        w = (robust[:, None] / sigma ** 2).reshape(-1)
        jac = _jacobian(pose, a, b, m)
        h = (jac.T @ sp.diags(w) @ jac).tocsc() + sp.identity(3 * m, format="csc") * 1e-6
        g = jac.T @ (w * r.reshape(-1))
        delta = spsolve(h, -g).reshape(m, 3)
        pose[:, :2] += delta[:, :2]
        pose[:, 2] = wrap(pose[:, 2] + delta[:, 2])
        if np.abs(delta).max() < 1e-3:
            break
    return pose, component


def _initial(m: int, a: np.ndarray, b: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Poses chained along a breadth-first tree of the constraints (each component from its first node)."""
    which = {}  # (from, to) -> the first constraint joining them
    for k, key in enumerate(zip(a.tolist(), b.tolist(), strict=True)):
        which.setdefault(key, k)
    both = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)).tocsr()
    both = (both + both.T).tocsr()
    pose = np.zeros((m, 3))
    seen = np.zeros(m, bool)
    for root in range(m):
        if seen[root]:
            continue
        order, pred = breadth_first_order(both, root, directed=False, return_predecessors=True)
        seen[order] = True
        for node in order[1:].tolist():
            parent = int(pred[node])
            k = which.get((parent, node))
            rel = z[k] if k is not None else inverse(z[which[(node, parent)]])  # the constraint, or its inverse
            pose[node] = compose(pose[parent], rel)
    return pose


def _residual(pose: np.ndarray, a: np.ndarray, b: np.ndarray, z: np.ndarray) -> np.ndarray:
    rel = relative_pose(pose, a, b)
    return np.concatenate([rel[:, :2] - z[:, :2], wrap(rel[:, 2:] - z[:, 2:])], 1)


def _jacobian(pose: np.ndarray, a: np.ndarray, b: np.ndarray, m: int) -> sp.csr_matrix:
    """d residual / d pose for every constraint: rows 3k..3k+2, columns 3a..3a+2 and 3b..3b+2."""
    n = len(a)
    d = pose[b, :2] - pose[a, :2]
    c, s = np.cos(pose[a, 2]), np.sin(pose[a, 2])
    rows, cols, vals = [], [], []

    def put(r: int, node: np.ndarray, col: int, v: np.ndarray) -> None:
        rows.append(3 * np.arange(n) + r)
        cols.append(3 * node + col)
        vals.append(v)

    # x residual: c dx + s dy
    put(0, a, 0, -c), put(0, a, 1, -s), put(0, a, 2, -s * d[:, 0] + c * d[:, 1])
    put(0, b, 0, c), put(0, b, 1, s)
    # y residual: -s dx + c dy
    put(1, a, 0, s), put(1, a, 1, -c), put(1, a, 2, -c * d[:, 0] - s * d[:, 1])
    put(1, b, 0, -s), put(1, b, 1, c)
    # yaw residual: yaw_b - yaw_a
    put(2, a, 2, -np.ones(n)), put(2, b, 2, np.ones(n))
    return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n, 3 * m)).tocsr()
