"""Loop closures chosen for global consistency: a look-alike stretch a block away is rejected, the
true joins are kept, and gtsam's GNC does the solve."""

from __future__ import annotations

import numpy as np
import pytest

from scaleframe.navigation import pose_graph
from scaleframe.navigation.loop_closure import OdometryNoise, select_closures, stretches
from scaleframe.navigation.pose_graph import rigid_alignment_error, solve


def _street(x0: float, x1: float, y: float) -> np.ndarray:
    """Poses every metre along a straight street from (x0, y) to (x1, y)."""
    n = int(round(abs(x1 - x0)))
    x = np.linspace(x0, x1, n + 1)[:-1]
    return np.c_[x, np.full(n, y), np.full(n, 0.0 if x1 > x0 else np.pi)]


def _road(y0: float, y1: float, x: float) -> np.ndarray:
    n = int(round(abs(y1 - y0)))
    y = np.linspace(y0, y1, n + 1)[:-1]
    return np.c_[np.full(n, x), y, np.full(n, np.pi / 2 if y1 > y0 else -np.pi / 2)]


#: a ladder of two parallel streets 30 m apart (a block), both driven east, joined by a road
#: driven back west between them: the two streets look alike
ROUTE = np.vstack([_street(0, 60, 0), _road(0, 15, 60), _street(60, 0, 15), _road(15, 30, 0), _street(0, 60, 30)])
LOWER = np.flatnonzero((ROUTE[:, 1] == 0) & (ROUTE[:, 0] >= 15) & (ROUTE[:, 0] < 45))
UPPER = np.flatnonzero((ROUTE[:, 1] == 30) & (ROUTE[:, 0] >= 15) & (ROUTE[:, 0] < 45))


def _odometry(truth: np.ndarray, yaw_drift: float, rng: np.random.Generator) -> np.ndarray:
    """Dead reckoning along ``truth``: each step's motion with a heading bias and a little noise."""
    rel = pose_graph.relative_rows(truth[:-1], truth[1:])
    rel[:, 2] += yaw_drift + rng.normal(0, 0.002, len(rel))
    rel[:, :2] *= 1 + rng.normal(0, 0.01, (len(rel), 1))
    out = [truth[0]]
    for r in rel:
        out.append(pose_graph.compose(out[-1], r))
    return np.array(out)


def _two_recordings(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Recordings A and B of the ladder (B's odometry drifting), the true matches (each node of A
    with B's at the same place, except where a sequence would not verify: every 10th) and the
    look-alikes (A's lower street with B's upper one). Returns truth, odom, recording, true, look-alike."""
    rng = np.random.default_rng(seed)
    n = len(ROUTE)
    truth = np.vstack([ROUTE, ROUTE])
    odom = np.vstack([_odometry(ROUTE, 0.0005, rng), _odometry(ROUTE, -0.002, rng)])
    recording = np.r_[np.zeros(n, np.int64), np.ones(n, np.int64)]
    true = np.array([[k, n + k] for k in range(n) if k % 10 != 5])
    look_alike = np.stack([LOWER, n + UPPER], 1)
    return truth, odom, recording, true, look_alike


def _select(odom: np.ndarray, recording: np.ndarray, matches: np.ndarray):
    order = np.arange(len(recording)) - np.searchsorted(recording, recording)
    along = np.zeros(len(recording))
    for rec in np.unique(recording):
        idx = np.flatnonzero(recording == rec)
        along[idx] = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(odom[idx, :2], axis=0), axis=1))]
    return select_closures(matches, recording, order, along, odom, OdometryNoise())


def _links(recording: np.ndarray) -> np.ndarray:
    along = np.flatnonzero(recording[1:] == recording[:-1])
    return np.stack([along, along + 1], 1)


def test_one_hypothesis_per_matched_stretch():
    truth, odom, recording, true, look_alike = _two_recordings()
    h = stretches(np.vstack([true, look_alike]), recording, np.arange(len(recording)) % len(ROUTE))
    # the true matches chain along the diagonal (a gap of one node is within the stretch gap)
    assert len(np.unique(h.label[:len(true)])) == 1
    assert len(np.unique(h.label[len(true):])) == 1 and h.label[-1] != h.label[0]
    assert sorted(h.size.tolist()) == [len(look_alike), len(true)]


def test_a_look_alike_stretch_a_block_away_is_rejected_and_the_true_joins_kept():
    truth, odom, recording, true, look_alike = _two_recordings()
    matches = np.vstack([true, look_alike])
    chosen = _select(odom, recording, matches)
    assert chosen.keep[:len(true)].all()
    assert not chosen.keep[len(true):].any()
    assert chosen.rejected_pairwise == len(look_alike)
    solution = solve(odom, _links(recording), matches[chosen.keep])
    assert (solution.component == 0).all()  # one frame for both recordings
    # both drift and no loop closes the ladder: the bend left is what their odometry drifts
    error = rigid_alignment_error(solution.pose, truth)
    assert np.median(error) < 1.0 and error.max() < 3.0
    assert np.linalg.norm(solution.pose[:len(ROUTE), :2] - solution.pose[len(ROUTE):, :2], axis=1).max() < 0.5


def test_a_case_a_least_squares_solve_folds_is_not_folded():
    # three recordings: A drives the lower street, B only the upper street, C the whole ladder.
    # B's one look-alike stretch with A (30 matches) outnumbers its true join with C (20), so a
    # least-squares solve with a Cauchy weight on every verified match, as the map's pose graph
    # was solved before, folds B onto the lower street
    rng = np.random.default_rng(1)
    a_idx = np.flatnonzero(ROUTE[:, 1] == 0)
    b_idx = np.flatnonzero((ROUTE[:, 1] == 30) & (ROUTE[:, 0] >= 10) & (ROUTE[:, 0] < 40))
    truth = np.vstack([ROUTE[a_idx], ROUTE[b_idx], ROUTE])
    odom = np.vstack([_odometry(ROUTE[a_idx], 0.001, rng), _odometry(ROUTE[b_idx], -0.001, rng),
                      _odometry(ROUTE, -0.0008, rng)])
    na, nb = len(a_idx), len(b_idx)
    recording = np.r_[np.zeros(na), np.ones(nb), np.full(len(ROUTE), 2)].astype(np.int64)
    c0 = na + nb
    ac = np.array([[k, c0 + a_idx[k]] for k in range(na) if k % 7 != 3])
    bc = np.array([[na + k, c0 + b_idx[k]] for k in range(0, nb) if k < 8 or k >= 18])  # two stretches, 20
    ab = np.array([[k, na + k - 10] for k in range(10, 40)])  # A's x 10..39 with B's x 0..29: a look-alike
    matches = np.vstack([ac, bc, ab])
    links = _links(recording)

    folded = _cauchy_solve(odom, links, matches)
    b_error = rigid_alignment_error(folded, truth)[na:c0]
    assert np.median(b_error) > 5.0  # the old kind of solve puts B on the wrong street

    chosen = _select(odom, recording, matches)
    assert chosen.keep[:len(ac) + len(bc)].all() and not chosen.keep[len(ac) + len(bc):].any()
    assert chosen.rejected_cycles == len(ab)
    solution = solve(odom, links, matches[chosen.keep])
    error = rigid_alignment_error(solution.pose, truth)
    assert np.median(error[na:c0]) < 1.0 and np.median(error) < 1.5  # B beside C; C bends as it drifts


def _cauchy_solve(odom: np.ndarray, links: np.ndarray, matches: np.ndarray) -> np.ndarray:
    """A least-squares solve with a Cauchy weight (2 m) on every match, from the same first guess."""
    import gtsam

    graph, initial = gtsam.NonlinearFactorGraph(), gtsam.Values()
    z = pose_graph.relative_rows(odom[links[:, 0]], odom[links[:, 1]])
    step = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.08, 0.08, 0.02]))
    for (i, j), zk in zip(links.tolist(), z, strict=True):
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(*zk), step))
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*odom[0]), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-3))))
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(2.0 / 0.7),
                                            gtsam.noiseModel.Diagonal.Sigmas(np.array([0.7, 0.7, 0.25])))
    for i, j in matches.tolist():
        graph.add(gtsam.BetweenFactorPose2(i, j, gtsam.Pose2(0, 0, 0), robust))
    parts = pose_graph._components(len(odom), links)
    for k, p in enumerate(pose_graph._initial(odom, parts, matches)):
        initial.insert(k, gtsam.Pose2(*p))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    return np.array([[result.atPose2(k).x(), result.atPose2(k).y(), result.atPose2(k).theta()]
                     for k in range(len(odom))])


def test_gtsam_gnc_does_the_solve(monkeypatch):
    import gtsam

    truth, odom, recording, true, look_alike = _two_recordings()
    calls = []
    real = gtsam.GncLMOptimizer

    def spy(graph, initial, params):
        calls.append((graph.size(), params.knownInliers))
        return real(graph, initial, params)

    monkeypatch.setattr(gtsam, "GncLMOptimizer", spy)
    links = _links(recording)
    solution = solve(odom, links, np.vstack([true, look_alike]))
    assert len(calls) == 1
    size, known = calls[0]
    assert size == len(links) + 2 + len(true) + len(look_alike)  # odometry, two gauges, the matches
    assert len(known) == len(links) + 2  # the odometry (and gauges) are known inliers
    # one final weight per match; GNC on its own keeps these look-alikes (the least-squares solve it
    # starts from folds the map onto them), which is why the closures are chosen before it
    assert solution.weight.shape == (len(true) + len(look_alike),)
    assert (solution.weight[len(true):] > 0.5).all()


def test_without_closures_each_recording_keeps_its_odometry_in_a_frame_of_its_own():
    truth, odom, recording, _, _ = _two_recordings()
    solution = solve(odom, _links(recording), np.zeros((0, 2), np.int64))
    assert len(set(solution.component.tolist())) == 2
    assert solution.pose == pytest.approx(odom, abs=1e-6)


def _ladder_dataset(step: float = 1.1):
    """Recordings A and B of a small ladder (the stub's world: appearance is position): a lower
    street y = 1 and an upper street y = 11, both driven east, joined by roads; the upper street
    looks exactly like the lower one. Each recording is two chunks of one drive; B drives 0.2 m to
    the side and its odometry drifts. Returns the dataset and the ground-truth poses."""
    from navigation_stubs import frame_at

    from scaleframe.data import OfflineDataset

    def leg(a, b):
        n = int(np.hypot(*np.subtract(b, a)) / step)
        t = np.arange(n)[:, None] * step / np.hypot(*np.subtract(b, a))
        yaw = np.arctan2(b[1] - a[1], b[0] - a[0])
        return np.c_[np.asarray(a) + t * np.subtract(b, a), np.full(n, yaw)]

    route = np.vstack([leg((2, 1), (22, 1)), leg((22, 1), (22, 6)), leg((22, 6), (1, 6)), leg((1, 6), (1, 11)),
                       leg((1, 11), (22, 11))])
    upper = route[:, 1] == 11
    rng = np.random.default_rng(0)
    truth, odoms, frames = [], [], []
    for side, drift in ((0.0, 0.0), (0.2, 0.004)):
        gt = route.copy()
        gt[:, 1] += side * np.cos(gt[:, 2])
        gt[:, 0] -= side * np.sin(gt[:, 2])
        truth.append(gt)
        odoms.append(_odometry(gt, drift, rng))
        look = gt.copy()
        look[upper, 1] -= 10.0  # the upper street shows the lower street's view
        frames.append(np.stack([frame_at(x, y) for x, y in look[:, :2]]))
    n = len(route)
    half = n // 2
    rgb, odom, gt = np.concatenate(frames), np.concatenate(odoms).astype(np.float32), np.concatenate(truth)
    ds = OfflineDataset.from_arrays(rgb, [half, n - half, half, n - half], np.zeros((2 * n, 2), np.float32),
                                    np.zeros(2 * n, bool), odom, ["morning", "morning", "afternoon", "afternoon"],
                                    recordings=[0, 0, 1, 1], continues=[False, True, False, True])
    return ds, gt.astype(np.float32)


def test_the_map_of_a_ladder_whose_two_streets_look_alike_keeps_the_true_joins_only():
    from navigation_stubs import MappingStub

    from scaleframe.navigation.config import MapConfig
    from scaleframe.navigation.topological_map import CROSS, STEP, build_map, map_quality

    ds, gt = _ladder_dataset()
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0, v_sequence=-3.0, sequence=2), gt_pose=gt)
    cross = tmap.edges[tmap.kinds == CROSS]
    apart = np.linalg.norm(gt[cross[:, 0], :2] - gt[cross[:, 1], :2], axis=1)
    assert len(cross) > 0 and apart.max() < 2.0  # no edge joins the two streets
    # the look-alikes were verified matches, rejected by their consistency with the odometry
    assert tmap.attrs["closures_verified"] > tmap.attrs["closures_kept"]
    assert tmap.attrs["closures_rejected_pairwise"] + tmap.attrs["closures_rejected_cycles"] > 0
    # the two chunks of each recording are one drive: a step joins them, and one frame holds both
    steps = tmap.edges[tmap.kinds == STEP]
    assert ((tmap.trajectory[steps[:, 0]] == 0) & (tmap.trajectory[steps[:, 1]] == 1)).any()
    assert map_quality(tmap)["routable_of_truth_connected"] > 0.95
    error = rigid_alignment_error(tmap.metric_pose, gt)
    assert np.median(error) < 0.5
