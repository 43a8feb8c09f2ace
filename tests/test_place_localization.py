"""The place recognizer where a place is asked for: the index, the belief, "lost", the map's edges."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from navigation_stubs import MappingStub, StubModel, frame_at

from scaleframe.data import OfflineDataset
from scaleframe.diagnostics import auroc, localization_along, lost_detection_poses
from scaleframe.navigation.config import MapConfig, NavigationConfig
from scaleframe.navigation.localization import BeliefTracker, Localizer
from scaleframe.navigation.place_index import PlaceIndex
from scaleframe.navigation.topological_map import TopologicalMap, build_map


def descriptor_of(xy: torch.Tensor) -> torch.Tensor:
    """A unit place descriptor of 2-D positions (x, y): similar when near, unlike when far apart."""
    x, y = xy[..., :1], xy[..., 1:2]
    d = torch.cat([torch.cos(x / 3), torch.sin(x / 3), torch.cos(y / 10), torch.sin(y / 10)], -1)
    return torch.nn.functional.normalize(d, dim=-1)


class PlaceStub(StubModel):
    """The stub bundle with a place recognizer that sees where a frame is drawn; V blind."""

    place = "a recognizer"

    def describe(self, rgb) -> torch.Tensor:
        return descriptor_of(self.encode(rgb))

    def value(self, z, z_goal):  # V that cannot tell places apart
        return torch.zeros(len(z))


def line_map(offset: float = 0.0) -> TopologicalMap:
    """Two trajectories along the same line (x = 0..9, y = 0 and y = offset)."""
    lat = torch.tensor([[float(i), 0.0] for i in range(10)] + [[float(i), offset] for i in range(10)])
    traj = np.array([0] * 10 + [1] * 10)
    edges = np.array([[i, i + 1] for i in range(19) if traj[i] == traj[i + 1]])
    return TopologicalMap(lat, np.arange(20), traj, np.zeros((20, 3), np.float32), None, edges,
                          np.ones(len(edges), np.float32))


def test_the_index_search_is_exact_on_small_maps_and_agrees_through_its_principal_components():
    gen = torch.Generator().manual_seed(0)
    # descriptors of 3,000 places on a low-dimensional manifold, as real ones are
    xy = torch.rand(3000, 2, generator=gen) * 60
    desc = torch.nn.functional.normalize(torch.cat([descriptor_of(xy), 0.05 * torch.randn(3000, 28, generator=gen)],
                                                   1), dim=1)  # 32-d
    traj = np.arange(3000) // 100
    exact = PlaceIndex(desc, traj)
    approx = PlaceIndex(desc, traj, exact_below=1000, dims=8, rerank=64)
    assert not exact.approximate and approx.approximate
    queries = desc[:200] + 0.01 * torch.randn(200, 32, generator=gen)
    agree = [exact.search(q, 1)[0][0] == approx.search(q, 1)[0][0] for q in queries]
    assert np.mean(agree) >= 0.95
    ids, sims = exact.search(desc[7], 5)
    assert ids[0] == 7 and sims[0] == pytest.approx(1.0, abs=1e-5) and (np.diff(sims.numpy()) <= 1e-6).all()
    assert torch.allclose(exact.similarities(desc[7], ids), sims)
    with pytest.raises(ValueError):
        PlaceIndex(desc, traj[:10])


def test_the_lost_threshold_is_what_the_map_reaches_against_other_trajectories():
    # two trajectories over the same places: every node's best match elsewhere is its twin (sim 1)
    same = PlaceIndex(descriptor_of(line_map().latents), line_map().trajectory)
    assert same.lost_threshold(0.05) == pytest.approx(1.0, abs=1e-5)
    # 10 m apart: the best match on the other trajectory is worse, and so is the threshold
    apart = PlaceIndex(descriptor_of(line_map(10.0).latents), line_map().trajectory)
    assert apart.lost_threshold(0.05) < same.lost_threshold(0.05) - 0.1
    one = PlaceIndex(descriptor_of(line_map().latents[:10]), np.zeros(10, np.int64))
    assert one.lost_threshold(0.05) == -1.0  # one trajectory: nothing to calibrate on, never lost


def test_the_place_belief_follows_the_robot_where_v_is_blind_and_says_lost_far_from_every_node():
    tmap = line_map(offset=0.3)
    tmap.metric_pose = np.c_[tmap.latents.numpy(), np.zeros(len(tmap.latents))].astype(np.float32)
    model = PlaceStub()
    cfg = NavigationConfig(belief_likelihood="place", lost_place_quantile=0.5)
    index = PlaceIndex(descriptor_of(tmap.latents), tmap.trajectory)
    tracker = BeliefTracker(Localizer(tmap, model, cfg, index))
    modes = []
    for i in range(10):
        z = torch.tensor([float(i), 0.1])
        loc = tracker.localize(z, descriptor_of(z), np.array([float(i), 0.0, 0.0]))  # with its odometry
        modes.append(int(tmap.latents[loc.node, 0]))
        assert not loc.lost and loc.place_similarity is not None and loc.place_threshold is not None
    # V scores every node alike; the place likelihood tells them apart (from the second frame: the
    # first frame's poses are drawn about its best matches, and the stub's places look alike 1 m apart)
    assert modes[1:] == list(range(1, 10))
    z = torch.tensor([5.0, 9.0])  # 9 m off the line
    far = tracker.localize(z, descriptor_of(z))
    assert far.lost and far.place_similarity < far.place_threshold
    with pytest.raises(ValueError):
        tracker.localize(z)  # the place likelihood needs the frame's descriptor
    with pytest.raises(ValueError):
        BeliefTracker(Localizer(tmap, model, cfg))  # ... and the map's


def test_the_navigator_localizes_by_place_when_asked_and_says_in_one_line_what_it_lacks():
    from scaleframe.errors import ConfigError
    from scaleframe.navigation.navigator import Navigator

    tmap = line_map(offset=0.3)
    tmap = TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom, None, tmap.edges, tmap.weights,
                          rgb=np.stack([frame_at(float(x), float(y)) for x, y in tmap.latents.tolist()]),
                          metric_pose=np.c_[tmap.latents.numpy(), np.zeros(len(tmap.latents))].astype(np.float32))
    cfg = NavigationConfig(belief_likelihood="place", lost_place_quantile=0.5)
    nav = Navigator(PlaceStub(), tmap, cfg, None)
    assert nav.localizes_by_place and nav.localizer.place is not None
    nav.set_goal(frame_at(9.0, 0.0))
    decision = nav.decide(frame_at(3.0, 0.1))
    assert int(tmap.latents[decision.localization.node, 0]) == 3 and not decision.localization.lost
    with pytest.raises(ConfigError) as err:
        Navigator(StubModel(), tmap, cfg, None)
    assert "\n" not in str(err.value) and "--stage 5 --resume" in str(err.value)
    assert "belief_likelihood" in str(err.value)


def test_localization_along_a_trajectory_drives_it_through_the_map_less_its_own_nodes():
    # three trajectories over one line; each held out in turn is found on the other two
    xs = np.arange(8) * 1.2
    rgb = np.stack([frame_at(x, y) for y in (0.0, 0.2, 0.4) for x in xs])
    odom = np.tile(np.c_[xs, np.zeros(8), np.zeros(8)], (3, 1)).astype(np.float32)
    ds = OfflineDataset.from_arrays(rgb, [8, 8, 8], np.zeros((24, 2), np.float32), np.zeros(24, bool), odom,
                                    ["morning", "afternoon", "morning"])
    gt = np.c_[odom[:, 0], np.repeat([0.0, 0.2, 0.4], 8), np.zeros(24)].astype(np.float32)
    tmap = build_map(ds, MappingStub(), MapConfig(v_edge=-3.0), gt_pose=gt)
    assert tmap.metric_pose is not None  # the poses carried by the trajectory's odometry find it
    carried = localization_along(PlaceStub(), tmap, ds, gt, [0, 1], NavigationConfig(belief_likelihood="place"),
                                 near_m=1.0)
    assert carried["localization_frames"] == 16 and carried["localization_ceiling"] == 1.0
    assert carried["localization_share"] >= 0.9  # (15 of 16 frames: the stub's places look alike 1.2 m apart)
    blind = localization_along(PlaceStub(), tmap, ds, gt, [0, 1], NavigationConfig(), near_m=1.0)
    assert blind["localization_share"] < 0.5  # V that cannot tell places apart cannot localize


def test_place_proposals_keep_the_map_from_joining_look_alike_places():
    # two parallel trajectories 20 m apart whose latents look alike (V cannot tell them apart), a
    # third that drives the first's places again and a fourth the second's; 25 nodes each, so a
    # node's own trajectory and its retrace hold more than the CANDIDATES it proposes
    from scaleframe.navigation.topological_map import CANDIDATES, MapError, pairwise_values

    n = 25
    xs = np.arange(n) * 1.05
    odom = np.tile(np.c_[xs, np.zeros(n), np.zeros(n)], (4, 1)).astype(np.float32)
    rgb = np.stack([frame_at(x, g) for g in (0.0, 0.5, 1.0, 1.5) for x in xs])
    ds = OfflineDataset.from_arrays(rgb, [n] * 4, np.zeros((4 * n, 2), np.float32), np.zeros(4 * n, bool), odom,
                                    ["morning"] * 4)
    where_y = np.repeat([0.0, 20.0, 0.0, 20.0], n)

    class Sees(StubModel):  # its place descriptor sees the true y; its latent and V do not
        place = "a recognizer"

        def describe(self, rgb) -> torch.Tensor:
            z = self.encode(rgb)
            y = torch.from_numpy(np.interp(z[:, 1].numpy(), [0.0, 0.5, 1.0, 1.5], [0.0, 20.0, 0.0, 20.0])).float()
            # x over the trajectories' 25 m within half a turn, the 20 m between them half a turn
            x, y = z[:, 0] / 10, y * math.pi / 20
            return torch.stack([x.cos(), x.sin(), y.cos(), y.sin()], 1) / math.sqrt(2)

    assert 2 * n - 1 >= CANDIDATES
    cfg = MapConfig(v_edge=-3.0, v_sequence=-3.0, sequence=2)
    tmap = build_map(ds, Sees(), cfg)
    assert tmap.num_nodes == 4 * n
    y = where_y[tmap.frames]
    # V alone would join the look-alike places 20 m apart: the same x, one latent step apart
    alike = np.stack([np.arange(n), np.arange(n) + n], 1)
    assert (pairwise_values(Sees(), tmap.latents, alike, 64) >= cfg.v_edge).all()
    e = tmap.edges[tmap.kinds == 1]
    assert (np.abs(y[e[:, 0]] - y[e[:, 1]]) > 5).sum() == 0  # the place recognizer never proposed them
    assert len(e) > 0  # the true revisits are joined

    with pytest.raises(MapError) as err:
        build_map(ds, StubModel(), cfg)  # no place recognizer to propose the cross edges
    assert "\n" not in str(err.value) and "place recognizer" in str(err.value)


class _Grid:
    def __init__(self) -> None:
        self.free = np.ones((30, 30), bool)

    def to_world(self, rows, cols):
        return np.stack([np.asarray(cols, float), np.asarray(rows, float)], -1)

    def is_free(self, xy) -> bool:
        return 0 <= xy[0] < 30 and 0 <= xy[1] < 30


def test_lost_detection_poses_lie_near_a_node_or_far_from_every_node():
    tmap = line_map()
    tmap = TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom,
                          np.c_[tmap.latents.numpy(), np.zeros(20)].astype(np.float32), tmap.edges, tmap.weights)
    near, far = lost_detection_poses(tmap, _Grid(), 50, seed=0)
    nodes = tmap.gt_pose[:, :2]
    d_near = np.linalg.norm(near[:, None, :2] - nodes[None], axis=-1).min(1)
    d_far = np.linalg.norm(far[:, None, :2] - nodes[None], axis=-1).min(1)
    assert len(near) == len(far) == 50 and (d_near <= 1.0 + 1e-9).all() and (d_far >= 6.0).all()
    # the place descriptor's best similarity tells the two apart on this map
    desc = descriptor_of(torch.from_numpy(nodes))
    best = lambda p: (descriptor_of(torch.from_numpy(p[:, :2]).float()) @ desc.T).max(1).values.numpy()  # noqa: E731
    assert auroc(-best(near), -best(far)) > 0.9


def test_where_the_localized_node_has_no_route_the_robot_routes_from_a_place_match_that_has_one():
    from scaleframe.navigation.navigator import Navigator

    tmap = line_map(offset=0.3)  # no cross edges: trajectory 0's nodes have no route to trajectory 1's
    tmap = TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom, None, tmap.edges, tmap.weights,
                          rgb=np.stack([frame_at(float(x), float(y)) for x, y in tmap.latents.tolist()]),
                          metric_pose=np.c_[tmap.latents.numpy(), np.zeros(len(tmap.latents))].astype(np.float32))
    cfg = NavigationConfig(belief_likelihood="place", lost_place_quantile=0.5)
    nav = Navigator(PlaceStub(), tmap, cfg, None)
    nav.set_goal(frame_at(9.0, 0.3), goal_node=19)
    decision = nav.decide(frame_at(3.0, 0.1))  # the twin on trajectory 0 is the better match
    assert tmap.trajectory[decision.localization.node] == 0
    assert decision.route[0] == 13 and decision.route[-1] == 19 and decision.phase == "route"


def test_a_robot_localized_on_another_trajectorys_node_of_its_route_place_keeps_its_route():
    from scaleframe.navigation.navigator import Navigator

    tmap = line_map(offset=0.3)
    tmap = TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom, None, tmap.edges, tmap.weights,
                          rgb=np.stack([frame_at(float(x), float(y)) for x, y in tmap.latents.tolist()]),
                          metric_pose=np.c_[tmap.latents.numpy(), np.zeros(len(tmap.latents))].astype(np.float32))
    cfg = NavigationConfig(belief_likelihood="place", lost_place_quantile=0.5, off_route_frames=2)
    nav = Navigator(PlaceStub(), tmap, cfg, None)
    nav.set_goal(frame_at(9.0, 0.3), goal_node=19)
    decisions = [nav.decide(frame_at(float(x), 0.1), (float(x), 0.0, 0.0)) for x in (2, 3, 4, 5, 6)]
    assert all(tmap.trajectory[d.localization.node] == 0 for d in decisions)  # the twins are the better match
    assert [d.replanned for d in decisions] == ["start", None, None, None, None]
    assert [d.route[0] for d in decisions] == [12, 13, 14, 15, 16]  # where on the route: trajectory 1's node
    strict = Navigator(PlaceStub(), tmap, cfg.model_copy(update={"route_place_margin": 0.0}), None)
    strict.set_goal(frame_at(9.0, 0.3), goal_node=19)
    replanned = [strict.decide(frame_at(float(x), 0.1), (float(x), 0.0, 0.0)).replanned for x in (2, 3, 4, 5, 6)]
    assert "off_route" in replanned
