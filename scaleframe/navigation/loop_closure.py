"""Loop closures chosen for global consistency, as multi-robot SLAM chooses them.

A verified match (:func:`scaleframe.navigation.topological_map.verify_matches`) says "these two
nodes are the same place, facing the same way". Look-alike places pass that test, and a look-alike
*stretch* of path is consistent with itself, so no test of one match at a time can reject it; only
its consistency with the rest of the data can. Here:

1. the verified matches are grouped into **hypotheses**, one per matched stretch (matches whose
   nodes advance together along their two recordings), so one aliased stretch casts one vote, as
   RRR clusters loop closures before testing them;
2. every two hypotheses between the same two recordings are tested for **pairwise consistency
   through odometry** (PCM, Mangelson et al. 2018): if node a1 is b1 and a2 is b2, the odometry
   from a1 to a2 must equal the odometry from b1 to b2, within a Mahalanobis bound whose covariance
   grows with the distance driven along each recording. The largest consistent set (by matches) is
   a maximum-weight clique of the consistency graph, found with networkx;
3. hypotheses across three recordings are tested **around cycles** (group-k consistency, Forsgren
   et al. 2022): a1 is b1, b2 is c2, c3 is a3, and the odometry legs b1 -> b2, c2 -> c3, a3 -> a1
   must close the loop. While a cycle fails, the hypothesis in the most failing cycles is dropped;
4. the survivors go to the pose graph's robust solve (:func:`scaleframe.navigation.pose_graph.solve`:
   graduated non-convexity in gtsam, odometry as known inliers), which rejects what is still
   inconsistent with the whole graph.

Recordings are the units odometry ties together: a long drive written in chunks is one recording
(``OfflineDataset.traj_recording``); a dataset of separate drives has one recording per trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from scaleframe.navigation.pose_graph import compose_rows, inverse_rows, relative_rows, wrap

#: hypotheses between one pair of recordings above this many are tested for a clique greedily
#: (networkx's exact search is exponential in the worst case)
EXACT_CLIQUE_MAX = 200
#: at most this many cycles tested per triple of recordings (drawn at random beyond it)
CYCLES_PER_TRIPLE = 20_000


@dataclass(frozen=True)
class OdometryNoise:
    """How far two nodes of one recording may be from what odometry says, after driving L m
    between them: ``xy_m + xy_per_m * L`` (m) and ``yaw_rad + yaw_per_rad * L`` (rad), one
    standard deviation; and a verified match's own spread."""

    xy_m: float = 0.3
    xy_per_m: float = 0.04
    yaw_rad: float = 0.05
    yaw_per_m: float = 0.003
    match_xy_m: float = 0.7
    match_yaw_rad: float = 0.25


@dataclass
class Hypotheses:
    """The verified matches grouped by stretch: ``label`` [N] (each match's hypothesis), and per
    hypothesis its representative match ``a``, ``b`` (nodes, ``recording[a] <= recording[b]``),
    its number of matches ``size`` and its recordings ``rec_a``, ``rec_b``."""

    label: np.ndarray
    a: np.ndarray
    b: np.ndarray
    size: np.ndarray
    rec_a: np.ndarray
    rec_b: np.ndarray

    def __len__(self) -> int:
        return len(self.a)


@dataclass
class Selection:
    """What :func:`select_closures` kept: ``keep`` [N] per match, and the counts it rejected."""

    keep: np.ndarray
    hypotheses: int
    rejected_unary: int
    rejected_pairwise: int
    rejected_cycles: int


def stretches(matches: np.ndarray, recording: np.ndarray, order: np.ndarray, gap: int = 3) -> Hypotheses:
    """Group ``matches`` [N, 2] into one hypothesis per matched stretch: two matches of the same
    two recordings are one stretch when both their ends lie within ``gap`` nodes of each other
    along their recordings (``order``: a node's position in its recording), chained."""
    matches = np.asarray(matches, np.int64).reshape(-1, 2)
    n = len(matches)
    if n == 0:
        z = np.zeros(0, np.int64)
        return Hypotheses(z, z, z, z, z, z)
    a, b = matches[:, 0].copy(), matches[:, 1].copy()
    swap = (recording[a] > recording[b]) | ((recording[a] == recording[b]) & (order[a] > order[b]))
    a[swap], b[swap] = b[swap], a[swap]
    parent = np.arange(n)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    pair = recording[a] * (int(recording.max()) + 1) + recording[b]
    for key in np.unique(pair):
        idx = np.flatnonzero(pair == key)
        if len(idx) < 2:
            continue
        pts = np.stack([order[a[idx]], order[b[idx]]], 1).astype(np.float64)
        for i, j in cKDTree(pts).query_pairs(gap, p=np.inf, output_type="ndarray").reshape(-1, 2):
            ri, rj = find(int(idx[i])), find(int(idx[j]))
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([find(i) for i in range(n)])
    _, label = np.unique(roots, return_inverse=True)
    label = label.reshape(-1)
    k = int(label.max()) + 1
    size = np.bincount(label, minlength=k)
    rep_a, rep_b = np.empty(k, np.int64), np.empty(k, np.int64)
    for h in range(k):  # the match in the middle of its stretch stands for it
        mine = np.flatnonzero(label == h)
        mid = mine[np.argsort(order[a[mine]], kind="stable")[len(mine) // 2]]
        rep_a[h], rep_b[h] = a[mid], b[mid]
    return Hypotheses(label, rep_a, rep_b, size, recording[rep_a], recording[rep_b])


def _odometry_sigma(driven: np.ndarray, noise: OdometryNoise) -> np.ndarray:
    """``[K, 3]`` standard deviations of a relative pose by odometry over ``driven`` m."""
    xy = noise.xy_m + noise.xy_per_m * driven
    return np.stack([xy, xy, noise.yaw_rad + noise.yaw_per_m * driven], -1)


def _chi2(residual: np.ndarray, variance: np.ndarray) -> np.ndarray:
    r = np.concatenate([residual[:, :2], wrap(residual[:, 2:])], 1)
    return (r ** 2 / variance).sum(1)


def _match_variance(count: int, noise: OdometryNoise) -> np.ndarray:
    return count * np.array([noise.match_xy_m ** 2, noise.match_xy_m ** 2, noise.match_yaw_rad ** 2])


def unary_chi2(h: Hypotheses, odom: np.ndarray, along: np.ndarray, noise: OdometryNoise) -> np.ndarray:
    """A hypothesis within one recording against that recording's own odometry (``inf`` where its
    two ends lie on two recordings): odometry from a to b should be the identity."""
    out = np.full(len(h), np.inf)
    same = np.flatnonzero(h.rec_a == h.rec_b)
    if len(same):
        a, b = h.a[same], h.b[same]
        rel = relative_rows(odom[a], odom[b])
        var = _odometry_sigma(np.abs(along[b] - along[a]), noise) ** 2 + _match_variance(1, noise)
        out[same] = _chi2(rel, var)
    return out


def pairwise_chi2(h: Hypotheses, i: np.ndarray, j: np.ndarray, odom: np.ndarray, along: np.ndarray,
                  noise: OdometryNoise) -> np.ndarray:
    """PCM's test of hypotheses ``i`` and ``j`` (same two recordings): a_i is b_i and a_j is b_j,
    so ``odom(a_i -> a_j)^-1 ∘ odom(b_i -> b_j)`` should be the identity."""
    o_a = relative_rows(odom[h.a[i]], odom[h.a[j]])
    o_b = relative_rows(odom[h.b[i]], odom[h.b[j]])
    residual = compose_rows(inverse_rows(o_a), o_b)
    var = (_odometry_sigma(np.abs(along[h.a[j]] - along[h.a[i]]), noise) ** 2
           + _odometry_sigma(np.abs(along[h.b[j]] - along[h.b[i]]), noise) ** 2 + _match_variance(2, noise))
    return _chi2(residual, var)


def consistent_clique(h: Hypotheses, members: np.ndarray, odom: np.ndarray, along: np.ndarray,
                      noise: OdometryNoise, chi2: float) -> np.ndarray:
    """The largest (by matches) pairwise-consistent subset of ``members`` (hypotheses of one
    recording pair): PCM's maximum-weight clique of the consistency graph."""
    if len(members) <= 1:
        return members
    i, j = np.triu_indices(len(members), 1)
    ok = pairwise_chi2(h, members[i], members[j], odom, along, noise) <= chi2
    graph = nx.Graph()
    for k, m in enumerate(members.tolist()):
        graph.add_node(k, weight=int(h.size[m]))
    graph.add_edges_from(zip(i[ok].tolist(), j[ok].tolist(), strict=True))
    if len(members) <= EXACT_CLIQUE_MAX:
        clique, _ = nx.max_weight_clique(graph, weight="weight")
        return members[np.sort(np.asarray(clique, np.int64))]
    # greedy: drop the hypothesis with the most inconsistent weight until none is left
    bad = nx.complement(graph)
    weight = h.size[members].astype(np.float64)
    while bad.number_of_edges():
        worst = max(bad.nodes, key=lambda v: (sum(weight[u] for u in bad[v]) / weight[v], -v))
        bad.remove_node(worst)
    return members[np.sort(np.asarray(list(bad.nodes), np.int64))]


def failing_cycles(h: Hypotheses, kept: np.ndarray, odom: np.ndarray, along: np.ndarray,
                   noise: OdometryNoise, chi2: float, seed: int = 0) -> np.ndarray:
    """Every cycle of three ``kept`` hypotheses through three recordings A-B, B-C, A-C whose
    odometry legs do not close it: ``[F, 3]`` hypothesis ids (at most :data:`CYCLES_PER_TRIPLE`
    cycles tested per triple of recordings, drawn at random beyond it)."""
    kept = kept[h.rec_a[kept] != h.rec_b[kept]]
    out = [np.zeros((0, 3), np.int64)]
    if len(kept) < 3:
        return out[0]
    rng = np.random.default_rng(seed)
    by_pair: dict[tuple[int, int], np.ndarray] = {}
    for key in sorted({(int(x), int(y)) for x, y in zip(h.rec_a[kept], h.rec_b[kept], strict=True)}):
        by_pair[key] = kept[(h.rec_a[kept] == key[0]) & (h.rec_b[kept] == key[1])]
    graph = nx.Graph(list(by_pair))
    for r1, r2, r3 in sorted(tuple(sorted(c)) for c in nx.enumerate_all_cliques(graph) if len(c) == 3):
        ab, bc, ac = by_pair[(r1, r2)], by_pair[(r2, r3)], by_pair[(r1, r3)]
        total = len(ab) * len(bc) * len(ac)
        flat = rng.choice(total, CYCLES_PER_TRIPLE, replace=False) if total > CYCLES_PER_TRIPLE else np.arange(total)
        x, rest = np.divmod(flat, len(bc) * len(ac))
        y, z = np.divmod(rest, len(ac))
        h1, h2, h3 = ab[x], bc[y], ac[z]
        # a1 = b1 (h1), b2 = c2 (h2), c3 = a3 (h3): b1 -> b2, c2 -> c3, a3 -> a1 closes the loop
        leg_b = relative_rows(odom[h.b[h1]], odom[h.a[h2]])
        leg_c = relative_rows(odom[h.b[h2]], odom[h.b[h3]])
        leg_a = relative_rows(odom[h.a[h3]], odom[h.a[h1]])
        residual = compose_rows(compose_rows(leg_b, leg_c), leg_a)
        var = (_odometry_sigma(np.abs(along[h.a[h2]] - along[h.b[h1]]), noise) ** 2
               + _odometry_sigma(np.abs(along[h.b[h3]] - along[h.b[h2]]), noise) ** 2
               + _odometry_sigma(np.abs(along[h.a[h1]] - along[h.a[h3]]), noise) ** 2
               + _match_variance(3, noise))
        bad = _chi2(residual, var) > chi2
        out.append(np.stack([h1[bad], h2[bad], h3[bad]], 1))
    return np.concatenate(out)


def break_failing_cycles(h: Hypotheses, failing: np.ndarray) -> np.ndarray:
    """The hypotheses to drop so that no failing cycle is left: greedily the one in the most
    failing cycles (the smaller first on a tie), counted again after each drop."""
    dropped: list[int] = []
    while len(failing):
        count = np.bincount(failing.reshape(-1), minlength=len(h))
        worst = int(np.lexsort((h.size, -count))[0])
        dropped.append(worst)
        failing = failing[~(failing == worst).any(1)]
    return np.asarray(dropped, np.int64)


def select_closures(matches: np.ndarray, recording: np.ndarray, order: np.ndarray, along: np.ndarray,
                    odom: np.ndarray, noise: OdometryNoise = OdometryNoise(), chi2: float = 11.34,
                    gap: int = 3) -> Selection:
    """Which verified ``matches`` [N, 2] are globally consistent with the odometry (module
    docstring, steps 1-3); per node ``recording``, ``order`` (position in its recording), ``along``
    (metres driven along it) and ``odom`` (its recording's odometry, one frame per recording).
    ``chi2``: the Mahalanobis bound of every test (3 degrees of freedom; 11.34 is the 99 % point)."""
    odom = np.asarray(odom, np.float64)
    h = stretches(matches, recording, order, gap)
    good = np.ones(len(h), bool)
    unary = unary_chi2(h, odom, along, noise)
    rejected_unary = np.isfinite(unary) & (unary > chi2)
    good &= ~rejected_unary
    kept = np.zeros(len(h), bool)
    pairs = h.rec_a * (int(recording.max()) + 1 if len(recording) else 1) + h.rec_b
    for key in np.unique(pairs[good]):
        members = np.flatnonzero(good & (pairs == key))
        kept[consistent_clique(h, members, odom, along, noise, chi2)] = True
    rejected_pairwise = good & ~kept
    rejected_cycles = np.zeros(len(h), bool)
    rejected_cycles[break_failing_cycles(h, failing_cycles(h, np.flatnonzero(kept), odom, along, noise, chi2))] = True
    kept &= ~rejected_cycles
    return Selection(keep=kept[h.label] if len(h) else np.zeros(0, bool), hypotheses=len(h),
                     rejected_unary=int(h.size[rejected_unary].sum()),
                     rejected_pairwise=int(h.size[rejected_pairwise].sum()),
                     rejected_cycles=int(h.size[rejected_cycles].sum()))
