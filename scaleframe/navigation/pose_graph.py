"""The map's nodes placed in one metric frame: a 2-D pose graph over odometry and loop closures.

Each recording's odometry is good over metres and drifts over its length (a few per cent of the
distance); a loop closure says "these two nodes are at the same place, facing the same way".
:func:`solve` finds one pose per node that agrees with both, as a pose-graph SLAM back end does:
gtsam's graduated non-convexity (GNC, Yang et al. 2020) with the truncated least squares loss, the
odometry marked as known inliers, so that closures the whole graph cannot agree with end with
weight 0. The map builder chooses the closures it gives it first
(:mod:`scaleframe.navigation.loop_closure`), then confirms single-frame matches where the solved
graph already puts two nodes within a few metres of each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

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


def inverse_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise inverse of ``[N, 3]`` poses."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([-(c * a[:, 0] + s * a[:, 1]), -(-s * a[:, 0] + c * a[:, 1]), wrap(-a[:, 2])], -1)


def relative_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise pose of ``b`` seen from ``a`` (``[N, 3]`` each): ``a^-1 ∘ b``."""
    d = b[:, :2] - a[:, :2]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], wrap(b[:, 2] - a[:, 2])], -1)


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
    """Noise of the constraints (standard deviations) and the robust solve's settings."""

    step_xy_m: float = 0.05  # an odometry link: this plus step_xy_per_m of its length
    step_xy_per_m: float = 0.03
    step_yaw_rad: float = 0.01  # ... and this plus step_yaw_per_rad of its turn
    step_yaw_per_rad: float = 0.03
    match_xy_m: float = 0.7  # a loop closure: the same place within about this ...
    match_yaw_rad: float = 0.25  # ... facing the same way within about this
    inlier_probability: float = 0.99  # GNC's TLS threshold: a closure's chi-square at this point
    # each of GNC's steps warm-starts Levenberg-Marquardt from the last: a few of its iterations
    # and a loose tolerance reject the same closures in a fraction of the time (results/)
    step_iterations: int = 5
    relative_tolerance: float = 1e-3
    # the solve keeps every keyframe_every-th node of a run of odometry links (and every node a
    # closure or another link touches); the nodes between follow their odometry, the solved
    # keyframes' correction spread along them
    keyframe_every: int = 5


@dataclass
class PoseGraphSolution:
    """``pose`` [M, 3] in one frame per connected ``component`` [M] (of the odometry links and
    the closures GNC kept), and each closure's final GNC ``weight`` [C] (1 inlier, 0 rejected)."""

    pose: np.ndarray
    component: np.ndarray
    weight: np.ndarray

    @property
    def inlier(self) -> np.ndarray:
        return self.weight > 0.5


def solve(odom: np.ndarray, links: np.ndarray, closures: np.ndarray,
          config: PoseGraphConfig = PoseGraphConfig()) -> PoseGraphSolution:
    """One pose per node (``odom`` [M, 3], each node's recording odometry) from the odometry
    ``links`` [L, 2] (node pairs of one recording, their relative pose by odometry) and the loop
    ``closures`` [C, 2] (same place, same heading), by GNC in gtsam with the links as known
    inliers. Each connected part of the links and closures has its own frame, its first node at
    its odometry pose. Runs of links between consecutive nodes are solved at their keyframes
    (``config.keyframe_every``) and filled in between by odometry."""
    import gtsam
    odom = np.asarray(odom, np.float64)
    m = len(odom)
    links = np.asarray(links, np.int64).reshape(-1, 2)
    closures = np.asarray(closures, np.int64).reshape(-1, 2)
    key, reduced, variance = _keyframes(m, links, closures, odom, config)
    index = np.full(m, -1, np.int64)
    index[key] = np.arange(len(key))
    z = relative_rows(odom[reduced[:, 0]], odom[reduced[:, 1]]) if len(reduced) else np.zeros((0, 3))
    graph = gtsam.NonlinearFactorGraph()
    for (i, j), zk, vk in zip(index[reduced].tolist(), z, variance, strict=True):
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*zk), gtsam.noiseModel.Diagonal.Variances(vk)))
    odometry_parts = _components(m, links)
    roots = np.unique(odometry_parts, return_index=True)[1]
    anchor = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-4]))
    for r in roots.tolist():  # each recording's gauge; a closure joining two moves one of them
        graph.add(gtsam.PriorFactorPose2(int(index[r]), gtsam.Pose2(*odom[r]), anchor if r == roots[0] else
                                         gtsam.noiseModel.Diagonal.Sigmas(np.array([1e4, 1e4, 1e2]))))
    known = list(range(graph.size()))
    match_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([config.match_xy_m, config.match_xy_m,
                                                             config.match_yaw_rad]))
    for i, j in index[closures].tolist():
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(0.0, 0.0, 0.0), match_noise))
    initial = gtsam.Values()
    for k, p in enumerate(_initial(odom, odometry_parts, closures)[key]):
        initial.insert(k, gtsam.Pose2(*p))
    if len(closures):
        params = gtsam.GncLMParams()
        params.setLossType(gtsam.GncLossType.TLS)
        params.setKnownInliers(known)
        params.setRelativeCostTol(config.relative_tolerance)
        base = gtsam.LevenbergMarquardtParams()
        base.setMaxIterations(config.step_iterations)
        base.setRelativeErrorTol(config.relative_tolerance)
        params.baseOptimizerParams = base
        optimizer = gtsam.GncLMOptimizer(graph, initial, params)
        optimizer.setInlierCostThresholdsAtProbability(config.inlier_probability)
        result = optimizer.optimize()
        weight = np.asarray(optimizer.getWeights(), np.float64)[len(known):]
    else:
        result, weight = initial, np.zeros(0)
    solved = np.array([[p.x(), p.y(), p.theta()] for p in map(result.atPose2, range(len(key)))]).reshape(-1, 3)
    pose = _fill_between(odom, key, solved, links)
    kept = closures[weight > 0.5] if len(closures) else closures
    component = _components(m, np.concatenate([links, kept]))
    # parts that no kept closure joins keep their own frame: each from its first node's odometry
    pose = _reanchor(pose, odom, component)
    return PoseGraphSolution(pose=pose, component=component, weight=weight)


def _link_variance(odom: np.ndarray, links: np.ndarray, config: PoseGraphConfig) -> np.ndarray:
    """``[L, 3]`` variances of the links' odometry: a base plus a share of the length and turn."""
    z = relative_rows(odom[links[:, 0]], odom[links[:, 1]]) if len(links) else np.zeros((0, 3))
    length = np.linalg.norm(z[:, :2], axis=1)
    sigma = np.stack([config.step_xy_m + config.step_xy_per_m * length] * 2
                     + [config.step_yaw_rad + config.step_yaw_per_rad * np.abs(z[:, 2])], 1)
    return sigma ** 2


def _keyframes(m: int, links: np.ndarray, closures: np.ndarray, odom: np.ndarray,
               config: PoseGraphConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nodes the solve keeps (sorted), its links between them and their variances: a run of
    links i -> i + 1 becomes links between its kept nodes, whose variances add up along it."""
    variance = _link_variance(odom, links, config)
    chain = links[:, 1] == links[:, 0] + 1
    has_next = np.zeros(m, bool)
    has_next[links[chain, 0]] = True
    has_prev = np.zeros(m, bool)
    has_prev[links[chain, 1]] = True
    keep = ~(has_next & has_prev)  # ends of runs, and nodes no run passes through
    keep[closures.reshape(-1)] = True
    keep[links[~chain].reshape(-1)] = True
    every = max(1, int(config.keyframe_every))
    if every > 1:
        start_of = np.maximum.accumulate(np.where(has_next & ~has_prev, np.arange(m), 0))
        keep |= ((np.arange(m) - start_of) % every == 0) & (has_next | has_prev)
    else:
        keep[:] = True
    key = np.flatnonzero(keep)
    # per-node variance of the chain link leaving it, summed between consecutive kept nodes
    out_var = np.zeros((m, 3))
    out_var[links[chain, 0]] = variance[chain]
    cumulative = np.vstack([np.zeros((1, 3)), np.cumsum(out_var, 0)])
    a, b = key[:-1], key[1:]
    joined = np.zeros(len(a), bool)
    if len(a):
        # consecutive kept nodes of one run: every node from a to b - 1 has its next link
        gaps = np.cumsum(~has_next)  # count of nodes without a next link up to each node
        joined = (gaps[b - 1] - np.r_[0, gaps][a]) == 0
    reduced = np.concatenate([np.stack([a[joined], b[joined]], 1), links[~chain]]).reshape(-1, 2)
    reduced_var = np.concatenate([cumulative[b[joined]] - cumulative[a[joined]], variance[~chain]]).reshape(-1, 3)
    return key, reduced, reduced_var


def _fill_between(odom: np.ndarray, key: np.ndarray, solved: np.ndarray, links: np.ndarray) -> np.ndarray:
    """Every node's pose: the kept ones as solved; one between two kept nodes of a run by its
    odometry from each, blended by how far along it lies (by node)."""
    m = len(odom)
    pose = odom.copy()
    pose[key] = solved
    missing = np.setdiff1d(np.arange(m), key)
    if len(missing) == 0:
        return pose
    at = np.searchsorted(key, missing)  # the kept nodes before and after each missing one
    a, b = key[at - 1], key[at]
    sa, sb = solved[at - 1], solved[at]
    from_a = compose_rows(sa, relative_rows(odom[a], odom[missing]))
    from_b = compose_rows(sb, relative_rows(odom[b], odom[missing]))
    w = ((missing - a) / (b - a))[:, None]
    xy = (1 - w) * from_a[:, :2] + w * from_b[:, :2]
    yaw = np.angle((1 - w[:, 0]) * np.exp(1j * from_a[:, 2]) + w[:, 0] * np.exp(1j * from_b[:, 2]))
    pose[missing] = np.column_stack([xy, yaw])
    return pose


def _components(m: int, pairs: np.ndarray) -> np.ndarray:
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    return connected_components(g, directed=False)[1]


def _initial(odom: np.ndarray, part: np.ndarray, closures: np.ndarray) -> np.ndarray:
    """Each odometry part at its odometry, moved rigidly onto the parts it shares the most
    closures with (a spanning tree of the parts, the largest first): the solve's first guess."""
    pose = odom.copy()
    parts = int(part.max()) + 1 if len(part) else 0
    if parts <= 1 or len(closures) == 0:
        return pose
    pa, pb = part[closures[:, 0]], part[closures[:, 1]]
    across = pa != pb
    count: dict[tuple[int, int], int] = {}
    for x, y in zip(pa[across].tolist(), pb[across].tolist(), strict=True):
        key = (min(x, y), max(x, y))
        count[key] = count.get(key, 0) + 1
    sizes = np.bincount(part, minlength=parts)
    placed = {int(np.argmax(sizes))}
    while True:
        best = max(((c, k) for k, c in count.items() if (k[0] in placed) != (k[1] in placed)), default=None)
        if best is None:
            return pose
        x, y = best[1]
        new = y if x in placed else x
        sel = across & (((pa == x) & (pb == y)) | ((pa == y) & (pb == x)))
        mine = np.where(part[closures[sel, 0]] == new, closures[sel, 0], closures[sel, 1])
        theirs = np.where(part[closures[sel, 0]] == new, closures[sel, 1], closures[sel, 0])
        transform = _rigid(pose[mine], pose[theirs])
        idx = np.flatnonzero(part == new)
        pose[idx] = compose(transform, pose[idx])
        placed.add(new)


def _rigid(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid 2-D motion (x, y, yaw) that best takes the points ``src`` onto ``dst`` (least
    squares; one pair: by their poses)."""
    if len(src) == 1:
        return compose(dst[0], inverse(src[0]))
    ms, md = src[:, :2].mean(0), dst[:, :2].mean(0)
    a, b = src[:, :2] - ms, dst[:, :2] - md
    yaw = float(np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum()))
    c, s = np.cos(yaw), np.sin(yaw)
    t = md - np.array([c * ms[0] - s * ms[1], s * ms[0] + c * ms[1]])
    return np.array([t[0], t[1], yaw])


def _reanchor(pose: np.ndarray, odom: np.ndarray, component: np.ndarray) -> np.ndarray:
    """Every part moved rigidly so that its first node is at its odometry pose (a part's frame is
    its own; this makes it reproducible)."""
    out = pose.copy()
    first = np.unique(component, return_index=True)[1]
    for r in first.tolist():
        idx = np.flatnonzero(component == component[r])
        transform = compose(odom[r], inverse(pose[r]))
        out[idx] = compose(transform, pose[idx])
    return out


def rigid_alignment_error(pose: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Each node's distance (m) from its true position after the one rigid motion that best takes
    ``pose`` [N, 3] onto ``truth`` [N, 3] (least squares)."""
    transform = _rigid(np.asarray(pose, np.float64), np.asarray(truth, np.float64))
    moved = compose(transform, np.asarray(pose, np.float64))
    return np.linalg.norm(moved[:, :2] - np.asarray(truth, np.float64)[:, :2], axis=1)
