"""The pose graph: the map's nodes in one metric frame, and the matches it confirms or drops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from navigation_stubs import MappingStub, frame_at

from scaleframe.data import OfflineDataset
from scaleframe.evaluation.oracles import trial_routes
from scaleframe.navigation.config import MapConfig
from scaleframe.navigation.pose_graph import (
    FRAME_JUMP_M,
    PoseGraphConfig,
    _keyframes,
    compose,
    compose_rows,
    in_first_frame,
    inverse,
    relative_pose,
    solve,
)
from scaleframe.navigation.routing import route_field
from scaleframe.navigation.topological_map import CROSS, build_map


def test_compose_and_inverse_undo_each_other():
    a, b = np.array([1.0, -2.0, 0.7]), np.array([[3.0, 0.5, -2.0], [0.0, 0.0, 3.0]])
    back = compose(inverse(a), compose(a, b))
    assert back[:, :2] == pytest.approx(b[:, :2])
    assert np.cos(back[:, 2] - b[:, 2]) == pytest.approx(np.ones(2))


def test_row_wise_compose_matches_the_single_pose_one():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    many = compose_rows(a, b)
    for k in range(5):
        assert many[k] == pytest.approx(compose(a[k], b[k]))


def _drive(n: int, step: float, yaw_bias: float) -> np.ndarray:
    """Odometry of ``n`` nodes driven straight ``step`` m apart, its heading drifting ``yaw_bias`` per node."""
    yaw = np.arange(n) * yaw_bias
    x = np.r_[0.0, np.cumsum(step * np.cos(yaw[:-1]))]
    y = np.r_[0.0, np.cumsum(step * np.sin(yaw[:-1]))]
    return np.c_[x, y, yaw]


def test_relative_pose_is_the_second_node_seen_from_the_first():
    pose = np.array([[1.0, 1.0, math.pi / 2], [1.0, 3.0, math.pi]])
    rel = relative_pose(pose, np.array([0]), np.array([1]))
    assert rel[0] == pytest.approx([2.0, 0.0, math.pi / 2])


def test_two_drifting_drives_of_one_line_agree_once_matched_and_a_look_alike_stands_out():
    # A and B drive the same 20 m line; B's odometry drifts 0.03 rad per node, which puts its end
    # 5.6 m off the line; matches at every fifth node, and one look-alike joining A's node 3 to
    # B's node 12 (9 m apart)
    a, b = _drive(20, 1.0, 0.0), _drive(20, 1.0, 0.03)
    odom = np.vstack([a, b])
    steps = np.array([[i, i + 1] for i in range(39) if i != 19])
    true = [[i, 20 + i] for i in (0, 5, 10, 15, 19)]
    solution = solve(odom, steps, np.array(true + [[3, 32]]))
    pose, component = solution.pose, solution.component
    assert (component == component[0]).all()
    assert solution.inlier.tolist() == [True] * len(true) + [False]  # GNC weighs the look-alike out
    apart = np.linalg.norm(pose[:20, :2] - pose[20:, :2], axis=1)
    assert apart.max() < 1.0  # every node of B beside A's, the unmatched ones too
    assert np.linalg.norm(a[-1, :2] - b[-1, :2]) > 5.0  # by odometry alone
    assert np.linalg.norm(pose[3, :2] - pose[32, :2]) > 5.0  # the look-alike is not believed
    # A alone is unbent: its nodes stay 1 m apart
    assert np.linalg.norm(np.diff(pose[:20, :2], axis=0), axis=1) == pytest.approx(np.ones(19), abs=0.05)
    # without matches, two trajectories are two components
    parts = solve(odom, steps, np.zeros((0, 2), np.int64)).component
    assert parts[0] != parts[20] and len(set(parts.tolist())) == 2


def turn_on_the_spot_dataset() -> tuple[OfflineDataset, np.ndarray]:
    """Four trajectories on the line y = 0, 1.2 m per frame, each with its own odometry from zero:
    0 drives out (+x) to 8.4 m; 1 drives out, turns round on the spot at 8.4 m and drives back;
    2 drives out to 4.8 m and turns round there, and its log ends; 3 drives back from 8.4 m.
    The stub sees a frame facing +x at (x, 0), facing -x at (x, 6), and in between while turning.
    Returns the dataset and the ground-truth poses."""
    out = np.arange(8) * 1.2
    spin = np.arange(1, 6) * 0.6
    frames, odom, gt, lengths = [], [], [], []

    def add(xs: np.ndarray, yaws: np.ndarray, offset: float = 0.0) -> None:
        frames.extend(frame_at(x, 6.0 * abs(math.sin(y / 2)) + offset) for x, y in zip(xs, yaws, strict=True))
        gt.extend(np.c_[xs, np.zeros(len(xs)), yaws])
        # each trajectory's odometry from its own start: its first pose at the origin facing +x
        rel_x = (xs - xs[0]) * math.cos(yaws[0])
        odom.extend(np.c_[rel_x, np.zeros(len(xs)), yaws - yaws[0]])
        lengths.append(len(xs))

    add(out, np.zeros(8))
    back = out[::-1][1:]
    add(np.r_[out, np.full(5, 8.4), np.full(1, 8.4), back], np.r_[np.zeros(8), spin, math.pi, np.full(7, math.pi)],
        0.05)
    add(np.r_[out[:5], np.full(6, 4.8)], np.r_[np.zeros(5), spin, math.pi], 0.02)
    add(out[::-1], np.full(8, math.pi), 0.03)
    rgb = np.stack(frames)
    n = len(rgb)
    ds = OfflineDataset.from_arrays(rgb, lengths, np.zeros((n, 2), np.float32), np.zeros(n, bool),
                                    np.asarray(odom, np.float32), ["morning"] * len(lengths))
    return ds, np.asarray(gt, np.float32)


def test_the_solve_at_keyframes_agrees_with_the_solve_at_every_node():
    # A and B drive a gently curving 60 m line, B's odometry drifting; matched every 7th node
    a, b = _drive(60, 1.0, 0.01), _drive(60, 1.0, 0.025)
    odom = np.vstack([a, b])
    links = np.array([[i, i + 1] for i in range(119) if i != 59])
    closures = np.array([[i, 60 + i] for i in range(0, 60, 7)])
    converged = dict(step_iterations=30, relative_tolerance=1e-7)
    every = solve(odom, links, closures, PoseGraphConfig(keyframe_every=1, **converged))
    keyed = solve(odom, links, closures, PoseGraphConfig(keyframe_every=5, **converged))
    assert np.abs(keyed.pose[:, :2] - every.pose[:, :2]).max() < 0.05
    assert np.abs(np.angle(np.exp(1j * (keyed.pose[:, 2] - every.pose[:, 2])))).max() < 0.01
    assert (keyed.weight > 0.5).all() and (every.weight > 0.5).all()
    # the solve kept the runs' ends, the matched nodes and every fifth node: 40 of 120
    key, reduced, variance = _keyframes(120, links, closures, odom, PoseGraphConfig(keyframe_every=5))
    assert {0, 59, 60, 119} <= set(key.tolist()) and set(closures.ravel().tolist()) <= set(key.tolist())
    assert len(key) == 40 and len(reduced) == len(key) - 2  # one link per gap, none across the two drives
    # a link's variance is the sum of the links it stands for
    full = _keyframes(120, links, closures, odom, PoseGraphConfig(keyframe_every=1))[2]
    assert np.allclose(variance.sum(0), full.sum(0))


def test_a_turn_on_the_spot_no_sequence_verifies_is_joined_through_the_pose_graph():
    ds, gt = turn_on_the_spot_dataset()
    config = dict(v_edge=-3.0, v_sequence=-3.0, sequence=2)
    with_graph = build_map(ds, MappingStub(), MapConfig(**config), gt_pose=gt)
    without = build_map(ds, MappingStub(), MapConfig(**config, metric_gate_m=0), gt_pose=gt)
    turned = int(np.flatnonzero(with_graph.trajectory == 2)[-1])  # trajectory 2 facing back at 4.8 m
    back = np.flatnonzero(with_graph.trajectory == 3)
    at = int(back[np.argmin(np.abs(with_graph.gt_pose[back, 0] - 4.8))])  # trajectory 3 passing 4.8 m
    edges = lambda tmap: {tuple(e) for e, k in zip(tmap.edges.tolist(), tmap.kinds, strict=True) if k == CROSS}  # noqa: E731
    assert (turned, at) in edges(with_graph) and (at, turned) in edges(with_graph)
    assert (turned, at) not in edges(without)  # its sequence is a turn on one side, nothing on the other
    for tmap in (with_graph, without):  # nothing joins places more than a frame (1.2 m) apart
        cross = tmap.edges[tmap.kinds == CROSS]
        assert np.linalg.norm(tmap.gt_pose[cross[:, 0], :2] - tmap.gt_pose[cross[:, 1], :2], axis=1).max() < 1.3
    # from trajectory 0 at 4.8 m back to the start: turning at 4.8 m instead of driving on to 8.4 m
    start = int(np.flatnonzero((with_graph.trajectory == 0) & np.isclose(with_graph.gt_pose[:, 0], 4.8))[0])
    goal = int(back[-1])
    near, far = route_field(with_graph, goal).distance[start], route_field(without, goal).distance[start]
    assert np.isfinite(far) and near < far - 5.0
    # map info's stretch says the same from the trial's poses: the map without the pose graph
    # routes the long way, over twice the drive ground truth knows
    trial = [{"trial_id": "back", "start": [4.8, 0.0, 0.0], "goal": [0.0, 0.0, math.pi]}]
    stretch = [trial_routes(tmap, trial)[0]["stretch"] for tmap in (with_graph, without)]
    assert stretch[0] == pytest.approx(1.0, abs=0.05) and stretch[1] > 2.0


def test_a_route_stays_in_the_first_nodes_frame_up_to_the_first_hop_longer_than_any_edge():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0 + FRAME_JUMP_M + 0.1, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert in_first_frame(poses) == 2  # the third node is in another part's frame, and so is all after it
    assert in_first_frame(poses[:2]) == 2 and in_first_frame(poses[:1]) == 1
    assert in_first_frame(poses[[0, 1, 3]]) == 3
