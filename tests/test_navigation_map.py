"""The topological map, localization and routes on hand-checkable inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from navigation_stubs import StubModel, frame_at

from scaleframe.data import OfflineDataset
from scaleframe.diagnostics import place_recognition
from scaleframe.navigation.config import MapConfig, NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localizer, best_of, node_step_distance
from scaleframe.navigation.routing import route_field
from scaleframe.navigation.topological_map import MapError, TopologicalMap, build_map, map_quality, select_nodes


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


def test_edges_follow_trajectories_and_value_and_routes_take_them(tmp_path):
    ds = straight_and_turning_dataset()
    tmap = build_map(ds, StubModel(), MapConfig(v_edge=-3.0, prune_below=-15.0, candidates=6, sequence=1))
    edges = {tuple(e) for e in tmap.edges.tolist()}
    assert {(0, 1), (1, 2), (2, 3), (4, 5), (5, 6)} <= edges  # along each trajectory
    # V = -2 * latent distance: nodes 1.2 apart give V = -2.4 >= -3 both ways; 2.4 apart do not
    assert (1, 0) in edges and (0, 2) not in edges
    assert not any(a < 4 <= b or b < 4 <= a for a, b in edges)  # the trajectories never meet in latent space
    weights = dict(zip(map(tuple, tmap.edges.tolist()), tmap.weights.tolist(), strict=True))
    assert weights[(0, 1)] == pytest.approx(2.4, abs=1e-5)

    field = route_field(tmap, goal=3)
    assert field.route(0) == [0, 1, 2, 3] and field.distance[0] == pytest.approx(3 * 2.4, abs=1e-4)
    assert not field.reachable(5)

    path = tmp_path / "map.h5"
    tmap.save(path)
    again = TopologicalMap.load(path)
    assert np.array_equal(again.edges, tmap.edges) and torch.equal(again.latents, tmap.latents)
    assert again.rgb is not None and again.rgb.shape == (7, 8, 8, 3)


def aliased_dataset() -> OfflineDataset:
    """Two 1.2 m-per-frame trajectories far apart in latent space, except one frame of the second
    that looks exactly like a frame of the first (a perceptual alias), and a third trajectory that
    retraces the first one for real."""
    first = [frame_at(x, 0) for x in np.arange(8) * 1.2]
    second = [frame_at(x, 20) for x in np.arange(8) * 1.2]
    second[4] = frame_at(4 * 1.2, 0)  # looks like frame 4 of the first trajectory
    third = [frame_at(x, 0.05) for x in np.arange(8) * 1.2]
    rgb = np.stack(first + second + third)
    odom = np.tile(np.c_[np.arange(8) * 1.2, np.zeros(8), np.zeros(8)], (3, 1)).astype(np.float32)
    n = len(rgb)
    return OfflineDataset.from_arrays(rgb, [8, 8, 8], np.zeros((n, 2), np.float32), np.zeros(n, bool), odom,
                                      ["morning"] * 3)


def test_edges_off_the_trajectories_need_matching_sequences_so_aliases_make_no_wormholes():
    ds = aliased_dataset()
    crossing = lambda tmap, a, b: {(i, j) for i, j in tmap.edges.tolist()  # noqa: E731
                                   if {int(tmap.trajectory[i]), int(tmap.trajectory[j])} == {a, b}}
    # where the frames were really taken: the second trajectory runs 20 m beside the other two
    gt = np.c_[ds.odom[:, 0], np.repeat([0.0, 20.0, 0.5], 8), np.zeros(24)].astype(np.float32)
    v_only = build_map(ds, StubModel(), MapConfig(v_edge=-3.0, candidates=6, sequence=0), gt_pose=gt)
    assert (4, 12) in crossing(v_only, 0, 1)  # V alone joins the alias to the first trajectory
    matched = build_map(ds, StubModel(), MapConfig(v_edge=-3.0, candidates=6, sequence=2), gt_pose=gt)
    assert crossing(matched, 0, 1) == set()  # its neighbours do not match: no wormhole
    assert (3, 19) in crossing(matched, 0, 2) and (19, 3) in crossing(matched, 0, 2)  # the real retrace stays
    assert map_quality(v_only)["wormhole_share"] > 0 and map_quality(matched)["wormhole_share"] == 0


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
    ds = aliased_dataset()
    gt = np.c_[ds.odom[:, 0], np.repeat([0.0, 20.0, 0.5], 8), np.zeros(24)].astype(np.float32)
    tmap = build_map(ds, StubModel(), MapConfig(v_edge=-3.0, candidates=6), gt_pose=gt)
    out = place_recognition(StubModel(), tmap, ds, gt, count=24)
    # the second trajectory has no true match anywhere else; the alias fools frame 4 of the first
    assert out["place_recognition_ceiling"] == pytest.approx(16 / 24)
    assert 14 / 24 <= out["place_recognition_v"] < out["place_recognition_ceiling"]
    assert 14 / 24 <= out["place_recognition_pixels"] < out["place_recognition_ceiling"]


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
    cfg = NavigationConfig(v_loc=-10.0, prefilter=20, belief_stay=0.2)  # a node per frame, as driven here
    tracker = BeliefTracker(Localizer(tmap, StubModel(), cfg))
    global_only = Localizer(tmap, StubModel(), cfg)
    modes = []
    for i in range(10):  # drive along trajectory 0, one node per frame
        z = torch.tensor([float(i), 0.0])
        modes.append(tracker.localize(z).node)
        if i == 5:  # one frame alone prefers the alias
            assert global_only.localize(z, None).node == 15
    assert modes[3:] == list(range(3, 10))  # the belief stayed on the track, node 5 included
    for i in range(3):  # kidnapped onto trajectory 1: the belief follows within a few frames
        loc = tracker.localize(torch.tensor([float(i), 20.0]))
    assert loc.node == 12 and not loc.lost and loc.searched == "belief"
    lost = tracker.localize(torch.tensor([3.0, 40.0]))  # nowhere on the map
    assert lost.lost


def test_the_latent_likelihood_tracks_the_driven_track_and_scales_by_the_node_step():
    tmap = aliased_line_map()
    assert node_step_distance(tmap) == pytest.approx(1.0)  # consecutive nodes lie 1 latent unit apart
    cfg = NavigationConfig(v_loc=-10.0, prefilter=20, belief_stay=0.2, belief_likelihood="latent")
    tracker = BeliefTracker(Localizer(tmap, StubModel(), cfg))
    modes = [tracker.localize(torch.tensor([float(i), 0.0])).node for i in range(10)]
    assert modes[3:] == list(range(3, 10))  # through the alias of node 5, as with V
    lost = tracker.localize(torch.tensor([3.0, 40.0]))  # "lost" is still V's word at the mode
    assert lost.lost and lost.value < -10.0
