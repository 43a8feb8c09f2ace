"""The topological map, localization and routes on hand-checkable inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from navigation_stubs import MappingStub, StubModel, frame_at

from scaleframe.data import OfflineDataset
from scaleframe.diagnostics import place_descriptor_recall, place_recognition
from scaleframe.navigation.config import MapConfig, NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localizer, best_of
from scaleframe.navigation.routing import route_field
from scaleframe.navigation.topological_map import (
    CROSS,
    STEP,
    MapError,
    TopologicalMap,
    build_map,
    map_quality,
    select_nodes,
)


def straight_and_turning_dataset() -> OfflineDataset:
    # trajectory 0 drives 0.3 m per frame along x; trajectory 1 turns 0.2 rad per frame on the spot
    t0 = np.c_[np.arange(13) * 0.3, np.zeros(13), np.zeros(13)]
    t1 = np.c_[np.zeros(7), np.zeros(7), np.arange(7) * 0.2]
    odom = np.vstack([t0, t1]).astype(np.float32)
    # the stub encodes frame i of trajectory 0 at (x, 0) and trajectory 1 at (10, yaw)
    rgb = np.stack([frame_at(x, 0) for x in t0[:, 0]] + [frame_at(10, 2 + yaw) for yaw in t1[:, 2]])
    n = len(odom)
    collisions = np.zeros(n, bool)
    return OfflineDataset.from_arrays(rgb, [13, 7], np.zeros((n, 2), np.float32), collisions, odom,
                                      ["morning", "afternoon"])


def test_nodes_are_kept_every_metre_or_half_radian_of_odometry():
    ds = straight_and_turning_dataset()
    nodes = select_nodes(ds.odom, ds.traj_start, ds.traj_length, MapConfig())
    # 0.3 m steps: kept at 0, 1.2 m (frame 4), 2.4 m (8), 3.6 m (12); 0.2 rad steps: every 3rd frame
    assert nodes.tolist() == [0, 4, 8, 12, 13, 16, 19]


def test_edges_are_the_driven_steps_forward_costed_in_metres_and_routes_take_them(tmp_path):
    ds = straight_and_turning_dataset()
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0, sequence=1))
    edges = {tuple(e) for e in tmap.edges.tolist()}
    # along each trajectory, forward in time only: nothing drove from node 1 back to node 0
    assert edges == {(0, 1), (1, 2), (2, 3), (4, 5), (5, 6)}
    assert set(tmap.kinds.tolist()) == {STEP}
    weights = dict(zip(map(tuple, tmap.edges.tolist()), tmap.weights.tolist(), strict=True))
    # costs are kept to float16's precision (about 1e-3 of the cost)
    assert weights[(0, 1)] == pytest.approx(1.2, rel=1e-3)  # 4 frames of 0.3 m by odometry
    assert weights[(4, 5)] == pytest.approx(0.5 * 0.6, rel=1e-3)  # turned 0.6 rad on the spot, 0.5 m/rad

    field = route_field(tmap, goal=3)
    assert field.route(0) == [0, 1, 2, 3] and field.distance[0] == pytest.approx(3.6, rel=1e-3)
    assert not field.reachable(5) and route_field(tmap, goal=0).route(3) == [3]  # no way back
    assert route_field(tmap, goal=3, exclude={(1, 2)}).reachable(0) is False  # a failed edge is left out

    path = tmp_path / "map.h5"
    tmap.save(path)
    again = TopologicalMap.load(path)
    assert np.array_equal(again.edges, tmap.edges) and torch.equal(again.latents, tmap.latents)
    assert np.array_equal(again.kinds, tmap.kinds) and again.attrs["cost_unit"] == "m"
    assert again.rgb is not None and again.rgb.shape == (7, 8, 8, 3)


def aliased_dataset(bending: bool = True) -> OfflineDataset:
    """1.2 m-per-frame trajectories: the first along y = 0; the second 20 m beside it, except one
    frame that looks exactly like frame 4 of the first (a perceptual alias); a third that retraces
    the first for real; and a fourth whose every frame looks like the first's but which bends
    (its odometry turns 0.3 rad per frame: the same look, another motion), unless ``bending=False``."""
    first = [frame_at(x, 0) for x in np.arange(8) * 1.2]
    second = [frame_at(x, 20) for x in np.arange(8) * 1.2]
    second[4] = frame_at(4 * 1.2, 0)  # looks like frame 4 of the first trajectory
    third = [frame_at(x, 0.05) for x in np.arange(8) * 1.2]
    fourth = [frame_at(x, 0.02) for x in np.arange(8) * 1.2]
    rgb = np.stack(first + second + third + fourth)
    straight = np.c_[np.arange(8) * 1.2, np.zeros(8), np.zeros(8)]
    yaw = np.arange(8) * 0.3
    bend = np.c_[np.cumsum(1.2 * np.cos(yaw)) - 1.2, np.cumsum(1.2 * np.sin(yaw)), yaw]
    odom = np.vstack([straight, straight, straight, bend]).astype(np.float32)
    k = 4 if bending else 3
    rgb, odom = rgb[:8 * k], odom[:8 * k]
    n = len(rgb)
    return OfflineDataset.from_arrays(rgb, [8] * k, np.zeros((n, 2), np.float32), np.zeros(n, bool), odom,
                                      ["morning"] * k)


def test_cross_edges_need_verified_sequences_so_planted_look_alikes_make_no_wormholes():
    ds = aliased_dataset()
    crossing = lambda tmap, a, b: {(i, j) for i, j, k in zip(*tmap.edges.T, tmap.kinds, strict=True)  # noqa: E731
                                   if k == CROSS and {int(tmap.trajectory[i]), int(tmap.trajectory[j])} == {a, b}}
    # where the frames were really taken: the second runs 20 m beside the first, the fourth bends away
    gt = ds.odom.copy()
    gt[8:16, 1] = 20.0
    gt[24:, 1] += 10.0
    # the sequence and odometry tests alone (the rest of the map's word is tested below, the pose
    # graph's in test_pose_graph.py)
    config = dict(v_edge=-3.0, v_sequence=-3.0, sequence=2, metric_gate_m=0)
    tmap = build_map(ds, MappingStub(), MapConfig(**config), gt_pose=gt)
    assert crossing(tmap, 0, 1) == set()  # the alias's neighbours do not match
    assert crossing(tmap, 0, 3) == set() and crossing(tmap, 2, 3) == set()  # alike, but it bends: odometry disagrees
    real = crossing(tmap, 0, 2)
    assert (3, 19) in real and (19, 3) in real  # the real retrace is joined both ways
    assert (0, 16) in real  # and at its ends, where one side's sequence is enough
    assert all(k == CROSS for (i, j), k in zip(map(tuple, tmap.edges.tolist()), tmap.kinds, strict=True)
               if tmap.trajectory[i] != tmap.trajectory[j])
    assert map_quality(tmap)["wormhole_share"] == 0
    # cross edges cost their base plus their doubt in metres: V = 0 at the retrace (identical frames)
    w = dict(zip(map(tuple, tmap.edges.tolist()), tmap.weights.tolist(), strict=True))
    assert w[(3, 19)] == pytest.approx(1.0, abs=1e-4)
    doubtful = build_map(ds, MappingStub(), MapConfig(**config, doubt_m_per_step=0.5, cross_cost_m=2.0), gt_pose=gt)
    w = dict(zip(map(tuple, doubtful.edges.tolist()), doubtful.weights.tolist(), strict=True))
    assert w[(3, 19)] == pytest.approx(2.0, abs=1e-4)


def test_bad_map_files_are_one_line_errors(tmp_path):
    with pytest.raises(MapError, match="does not exist"):
        TopologicalMap.load(tmp_path / "none.h5")
    (tmp_path / "notes.h5").write_text("x")
    with pytest.raises(MapError, match="not a map file"):
        TopologicalMap.load(tmp_path / "notes.h5")


def line_map(n: int = 20) -> TopologicalMap:
    """Two trajectories of 10 nodes each; node i at latent (i, 0), both rows far apart in y."""
    lat = torch.tensor([[float(i % 10), 0.0 if i < 10 else 50.0] for i in range(n)])
    traj = np.array([0] * 10 + [1] * 10)
    edges = np.array([[i, i + 1] for i in range(n - 1) if traj[i] == traj[i + 1]])
    return TopologicalMap(lat, np.arange(n), traj, np.zeros((n, 3), np.float32), None, edges,
                          np.ones(len(edges), np.float32))


def test_best_of_maps_the_window_index_back_to_the_global_node_id():
    candidates = np.array([13, 14, 15, 16, 17])
    node, value = best_of(torch.tensor([-5.0, -4.0, -3.0, -0.5, -2.0]), candidates)
    assert (node, value) == (16, -0.5)  # the 4th candidate is node 16, not node 3


def test_window_localization_returns_global_ids_and_falls_back_to_global_search():
    loc = Localizer(line_map(), StubModel(), NavigationConfig(window=2, v_loc=-10.0))
    assert loc.window(15).tolist() == [13, 14, 15, 16, 17]
    z = torch.tensor([6.0, 50.0])  # exactly node 16 (6th node of the second trajectory)
    found = loc.localize(z, last=15)
    assert (found.node, found.searched, found.lost) == (16, "window", False)
    # the window around node 2 holds nothing near: the global search finds node 16 anyway
    found = loc.localize(z, last=2)
    assert (found.node, found.searched, found.lost) == (16, "global", False)
    # far from every node: lost, and the best node is still reported
    lost = loc.localize(torch.tensor([6.0, 25.0]), last=15)
    assert lost.lost and lost.value < -10.0 and lost.searched == "global"


def test_large_maps_prefilter_in_a_pca_projection_and_still_find_the_node():
    gen = torch.Generator().manual_seed(0)
    n = 25_000
    # latents of low intrinsic dimension, as a trajectory's frames are
    lat = torch.randn(n, 6, generator=gen) @ torch.randn(6, 32, generator=gen) * 3
    tmap = TopologicalMap(lat, np.arange(n), np.zeros(n, np.int64), np.zeros((n, 3), np.float32), None,
                          np.array([[0, 1]]), np.ones(1, np.float32))
    loc = Localizer(tmap, StubModel(), NavigationConfig(exact_prefilter_below=20_000, prefilter_dims=8))
    assert loc.basis is not None and loc.keys.shape == (n, 8)
    for node in (7, 12_345, 24_999):
        z = lat[node] + 0.01 * torch.randn(32, generator=gen)
        assert loc.localize(z, None).node == node


def test_place_recognition_counts_frames_fooled_by_an_alias():
    ds = aliased_dataset(bending=False)
    gt = np.c_[ds.odom[:, 0], np.repeat([0.0, 20.0, 0.5], 8), np.zeros(24)].astype(np.float32)
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0), gt_pose=gt)
    out = place_recognition(StubModel(), tmap, ds, gt, count=24)
    # the second trajectory has no true match anywhere else; the alias fools frame 4 of the first
    assert out["place_recognition_ceiling"] == pytest.approx(16 / 24)
    assert 14 / 24 <= out["place_recognition_v"] < out["place_recognition_ceiling"]
    assert 14 / 24 <= out["place_recognition_pixels"] < out["place_recognition_ceiling"]


class _DescribingStub(StubModel):
    """The stub with a place descriptor of where its frames are drawn (unit norm)."""

    def describe(self, rgb) -> torch.Tensor:
        z = self.encode(rgb)
        d = torch.stack([torch.cos(z[:, 0] / 3), torch.sin(z[:, 0] / 3), torch.cos(z[:, 1] / 30),
                         torch.sin(z[:, 1] / 30)], 1)
        return torch.nn.functional.normalize(d, dim=1)


def test_place_descriptor_recall_counts_frames_fooled_by_an_alias():
    ds = aliased_dataset(bending=False)
    gt = np.c_[ds.odom[:, 0], np.repeat([0.0, 20.0, 0.5], 8), np.zeros(24)].astype(np.float32)
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0), gt_pose=gt)
    out = place_descriptor_recall(_DescribingStub(), tmap, ds, gt, count=24)
    assert out["place_heldout_ceiling"] == pytest.approx(16 / 24)
    assert 14 / 24 <= out["place_heldout_recall"] < out["place_heldout_ceiling"]
    assert out["place_nodes_recall"] < out["place_nodes_ceiling"]  # the alias node is matched wrongly
    assert "place_across_lighting_recall" not in out  # the data has one lighting
    held = place_descriptor_recall(_DescribingStub(), tmap, ds, gt, heldout=[1], count=24)
    assert held["place_heldout_ceiling"] == 0.0  # the second trajectory's places are nowhere else


def aliased_line_map() -> TopologicalMap:
    """Trajectory 0 (nodes 0-9) at latents (i, 0.2); trajectory 1 (nodes 10-19) at (i, 20), except
    node 15, a perceptual alias of the place of node 5: latent (5, 0)."""
    lat = torch.tensor([[float(i), 0.2] for i in range(10)] + [[float(i), 20.0] for i in range(10)])
    lat[15] = torch.tensor([5.0, 0.0])
    traj = np.array([0] * 10 + [1] * 10)
    edges = np.array([[i, i + 1] for i in range(19) if traj[i] == traj[i + 1]])
    return TopologicalMap(lat, np.arange(20), traj, np.zeros((20, 3), np.float32), None, edges,
                          np.ones(len(edges), np.float32))


def test_the_belief_keeps_to_the_driven_track_through_an_alias_and_follows_a_kidnapped_robot():
    tmap = aliased_line_map()
    cfg = NavigationConfig(v_loc=-10.0, prefilter=20)
    tracker = BeliefTracker(Localizer(tmap, StubModel(), cfg))
    global_only = Localizer(tmap, StubModel(), cfg)
    modes = []
    for i in range(10):  # drive along trajectory 0, a node in 5 frames (the belief's BELIEF_STAY)
        z = torch.tensor([float(i), 0.0])
        modes += [tracker.localize(z).node for _ in range(5)]
        if i == 5:  # one frame alone prefers the alias
            assert global_only.localize(z, None).node == 15
    assert modes[4::5] == list(range(10)) and 15 not in modes  # the belief stayed on the track
    for i in range(3):  # kidnapped onto trajectory 1: the belief follows within a few frames
        for _ in range(5):
            loc = tracker.localize(torch.tensor([float(i), 20.0]))
    assert loc.node == 12 and not loc.lost and loc.searched == "belief"
    lost = tracker.localize(torch.tensor([3.0, 40.0]))  # nowhere on the map
    assert lost.lost


def test_the_goal_image_is_looked_up_by_its_place_descriptor_when_asked(monkeypatch):
    from scaleframe.errors import ConfigError
    from scaleframe.navigation import navigator
    from scaleframe.navigation.navigator import Navigator

    ds = aliased_dataset(bending=False)
    gt = np.c_[ds.odom[:, 0], np.repeat([0.0, 20.0, 0.5], 8), np.zeros(24)].astype(np.float32)
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0), gt_pose=gt)

    class BlindValue(_DescribingStub):
        place = "a recognizer"  # what the navigator checks for; describe() is the stub's

        def value(self, z, z_goal):  # V that cannot tell places apart: every node scores the same
            return torch.zeros(len(z))

    goal = frame_at(6 * 1.2, 20.0)  # the second trajectory's sixth place
    monkeypatch.setattr(navigator, "GOAL_MARGIN", 0.0)  # the single best match
    nav = Navigator(BlindValue(), tmap, NavigationConfig(goal_lookup="place"), None)
    loc = nav.set_goal(goal)
    assert loc.searched == "place" and tmap.trajectory[loc.node] == 1 and abs(gt[tmap.frames[loc.node], 0] - 7.2) < 0.1
    assert nav.goal_node == loc.node
    # near matches weighed: the one more of the map has a route to (the look-alike next to it, here)
    monkeypatch.setattr(navigator, "GOAL_MARGIN", 0.1)
    weighed = Navigator(BlindValue(), tmap, NavigationConfig(goal_lookup="place"), None)
    node = weighed.set_goal(goal).node
    reach = lambda n: int(np.isfinite(route_field(tmap, n).distance).sum())  # noqa: E731
    assert tmap.trajectory[node] == 1 and reach(node) >= reach(loc.node)
    by_value = Navigator(BlindValue(), tmap, NavigationConfig(goal_lookup="value"), None).set_goal(goal)
    assert by_value.searched == "global"
    with pytest.raises(ConfigError) as err:
        Navigator(StubModel(), tmap, NavigationConfig(goal_lookup="place"), None).set_goal(goal)
    assert "\n" not in str(err.value) and "--stage 5 --resume" in str(err.value)
