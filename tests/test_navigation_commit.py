"""The navigator commits to its route: kept while on it, planned again when an edge fails, and
finished by a final approach on the goal image (stub model: latent = position, V = -2 distance)."""

from __future__ import annotations

import numpy as np
import torch
from navigation_stubs import StubModel, frame_at

from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.localization import Localization
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.topological_map import CROSS, STEP, TopologicalMap


def two_lane_map() -> TopologicalMap:
    """Two trajectories along the same 10 places, x = 0..9: A (nodes 0-9) at latents (x, 0) and B
    (nodes 10-19) at (x, 0.4), each driven forward, joined both ways at every place."""
    lat = torch.tensor([[float(i), 0.0] for i in range(10)] + [[float(i), 0.4] for i in range(10)])
    traj = np.array([0] * 10 + [1] * 10)
    steps = [[i, i + 1] for i in range(9)] + [[10 + i, 11 + i] for i in range(9)]
    cross = [[i, 10 + i] for i in range(10)] + [[10 + i, i] for i in range(10)]
    edges = np.array(steps + cross)
    # lane B costs a little more: routes keep to lane A unless A fails
    weights = np.array([1.0] * 9 + [1.2] * 9 + [0.5] * 20, np.float32)
    kinds = np.array([STEP] * 18 + [CROSS] * 20, np.uint8)
    return TopologicalMap(lat, np.arange(20), traj, np.zeros((20, 3), np.float32), None, edges, weights,
                          kinds=kinds)


class WindowNavigator(Navigator):
    """Localizes every frame by the best node by V in the window around the last node (a global
    search when that fails), so that the stub's frames land on the nodes these tests name."""

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        return self.localizer.localize(z_t, self.last_node)


def navigator(**kw) -> Navigator:
    cfg = NavigationConfig(window=1, v_reached=-1.0, **kw)
    nav = WindowNavigator(StubModel(), two_lane_map(), cfg, None)
    nav.reset(rate_hz=5.0)
    return nav


class FlickeringNavigator(Navigator):
    """Localizes every other frame on lane B's node of the place (as a belief torn between two
    trajectories of one place does)."""

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        x = int(round(float(z_t[0])))
        return Localization(x + 10 * (x % 2), 0.0, False, "given")


def test_the_route_is_kept_while_localization_flickers_between_the_lanes_of_one_place():
    nav = FlickeringNavigator(StubModel(), two_lane_map(), NavigationConfig(window=1, v_reached=-1.0), None)
    nav.reset(rate_hz=5.0)
    nav.set_goal(frame_at(9, 0))
    decisions = [nav.decide(frame_at(x, 0)) for x in range(9)]  # one place a frame
    first = decisions[0].route
    assert decisions[0].replanned == "start" and first == tuple(range(10))  # lane A to the goal
    assert [d.replanned for d in decisions[1:]] == [None] * 8  # never planned again
    assert all(d.route == first[nav_pos:] for nav_pos, d in enumerate(decisions))  # it moved along one route
    assert {d.localization.node for d in decisions[1::2]} <= set(range(10, 20))  # localized on lane B meanwhile


def test_a_waypoint_not_reached_in_its_budget_fails_its_edge_and_the_route_goes_around_it():
    nav = navigator(waypoint_budget_s=1.0)  # 5 frames at 5 Hz
    nav.set_goal(frame_at(9, 0))
    decisions = [nav.decide(frame_at(3, 0)) for _ in range(8)]  # stuck at x = 3 on lane A
    failed = [d for d in decisions if d.failed_edge is not None]
    assert len(failed) == 1 and failed[0].failed_edge == (3, 4) and failed[0].replanned == "edge_failed"
    assert nav.failed == {(3, 4)}
    new_route = failed[0].route
    assert (3, 4) not in set(zip(new_route[:-1], new_route[1:], strict=True))
    assert new_route[:3] == (3, 13, 14)  # over to lane B at this place, on along B
    # a robot that then moves on along lane B keeps the new route
    later = [nav.decide(frame_at(x, 0.4)) for x in (4, 5, 6)]
    assert [d.replanned for d in later] == [None, None, None]


def test_localized_off_the_route_for_some_frames_plans_again():
    nav = navigator(off_route_frames=2)
    nav.set_goal(frame_at(9, 0))
    nav.decide(frame_at(0, 0))
    jumped = [nav.decide(frame_at(7, 0.4)) for _ in range(2)]  # kidnapped to lane B, 7 m on
    assert [d.replanned for d in jumped] == [None, "off_route"]
    assert jumped[1].route[0] == 17


def test_after_the_goal_node_a_final_approach_drives_on_the_goal_image_until_v_says_here():
    nav = navigator()
    nav.set_goal(frame_at(12, 0))  # 3 m beyond the last node: V(node 9, goal) = -6, short of v_arrive
    assert nav.goal_node == 9
    at_node = nav.decide(frame_at(9, 0))
    assert at_node.mode == "navigate" and at_node.phase == "final" and at_node.waypoint == 9
    assert at_node.action.tolist() == [1.0, 0.0]  # the policy toward the goal image, not the node
    on = [nav.decide(frame_at(x, 0)) for x in (10.0, 11.2)]
    assert [d.mode for d in on] == ["navigate", "arrived"]  # V = -4 drives on; V = -1.6 >= -2 is here
    assert on[1].phase == "final"


def one_way_map() -> TopologicalMap:
    """One trajectory along x = 0..9, driven forward only: no route leads back from x = 9 to x = 0."""
    lat = torch.tensor([[float(i), 0.0] for i in range(10)])
    edges = np.array([[i, i + 1] for i in range(9)])
    return TopologicalMap(lat, np.arange(10), np.zeros(10, np.int64), np.zeros((10, 3), np.float32), None, edges,
                          np.ones(9, np.float32), kinds=np.full(9, STEP, np.uint8))


def test_with_no_route_to_the_goal_the_robot_stops_instead_of_driving_at_the_goal_image():
    nav = WindowNavigator(StubModel(), one_way_map(), NavigationConfig(window=1, v_reached=-1.0),
                    None)
    nav.reset(rate_hz=5.0)
    nav.set_goal(frame_at(0, 0))
    d = nav.decide(frame_at(9, 0))  # at x = 9, facing on: the map knows no way back
    assert d.mode == "arrived" and d.phase == "no_route" and not d.action.any()


class OffRouteNavigator(Navigator):
    """Localizes on lane B, beyond the route's window, from frame 3 on (as a robot that went astray)."""

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        x = int(round(float(z_t[0])))
        return Localization(x if self.t < 3 else 19, 0.0, False, "given")


def test_a_route_that_does_not_reach_the_goal_does_not_replace_one_that_does():
    tmap = two_lane_map()
    keep = [i for i, (a, b) in enumerate(tmap.edges) if not (a >= 10 and b < 10)]  # lane B cannot cross back
    tmap.edges, tmap.weights, tmap.kinds = tmap.edges[keep], tmap.weights[keep], tmap.kinds[keep]
    nav = OffRouteNavigator(StubModel(), tmap, NavigationConfig(window=1, v_reached=-1.0),
                            None)
    nav.reset(rate_hz=5.0)
    nav.set_goal(frame_at(9, 0))  # the goal: lane A's end, which lane B's end (node 19) cannot reach
    # from frame 3 on it sees nothing like lane A (V to its nodes below V_loc): no routable node nearby
    decisions = [nav.decide(frame_at(x, 0 if x < 3 else 8.0)) for x in range(8)]
    assert decisions[0].route[-1] == 9
    assert "off_route" in [d.replanned for d in decisions]  # it planned again ...
    assert all(d.mode == "navigate" for d in decisions) and nav.route[-1] == 9  # ... and kept the route it had


def turning_map() -> TopologicalMap:
    """Lane A (nodes 0-9) east along x = 0..9 to the goal, and lane W (nodes 10-19) at the same
    places facing west, x = 9..0, which reaches lane A only at its west end (a U-turn at x = 0):
    from W's node at x = 3 the map's route is 3 m back west and 9 m east again."""
    lat = torch.tensor([[float(i), 0.0] for i in range(10)] + [[float(9 - i), -0.4] for i in range(10)])
    traj = np.array([0] * 10 + [1] * 10)
    edges = np.array([[i, i + 1] for i in range(9)] + [[10 + i, 11 + i] for i in range(9)] + [[19, 0]])
    kinds = np.array([STEP] * 18 + [CROSS], np.uint8)
    return TopologicalMap(lat, np.arange(20), traj, np.zeros((20, 3), np.float32), None, edges,
                          np.ones(19, np.float32), kinds=kinds)


class TurningNavigator(Navigator):
    """On lane A at x = 3 until frame 2; from then on it sees lane W's node of its place (x = 3,
    facing west), as a robot that turned on the spot toward an obstacle does."""

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        x = int(round(float(z_t[0])))
        return Localization(x if self.t < 2 else 19 - x, 0.0, False, "given")


def test_a_robot_that_turned_on_the_spot_keeps_its_route_and_plans_again_once_it_moved_away():
    def run(moved_m: float) -> list:
        nav = TurningNavigator(StubModel(), turning_map(), NavigationConfig(
            window=1, v_reached=-1.0, off_route_frames=2), None)
        nav.reset(rate_hz=5.0)
        nav.set_goal(frame_at(9, 0))
        odom = [np.array([3.0, 0.0, 0.0])] * 2 + [np.array([3.0 + moved_m, 0.0, np.pi])] * 4
        return [nav.decide(frame_at(3, 0), o) for o in odom]

    kept = run(0.0)  # turned on the spot: the route it has (6 m on) beats W's (12 m round)
    assert kept[0].route[0] == 3 and [d.replanned for d in kept[1:]] == [None] * 5
    assert all(d.route[-1] == 9 and d.route[0] == 3 for d in kept)
    moved = run(4.0)  # 4 m from where it was on the route (over KEEP_ROUTE_M): planned again from where it is
    assert "off_route" in [d.replanned for d in moved] and moved[-1].route[0] == 16


class BesideNavigator(Navigator):
    """Localizes every frame on lane B's node of the place the frame's x (its red channel) names,
    while the frame itself looks like lane A's node one place behind (V prefers that one)."""

    def localize(self, z_t: torch.Tensor, place: torch.Tensor | None = None) -> Localization:
        return Localization(10 + int(round(float(z_t[0]))) + 1, 0.0, False, "given")


def test_on_a_map_with_metric_poses_the_robot_is_at_the_route_node_nearest_its_localized_node():
    tmap = two_lane_map()
    # the pose graph's poses: lane B 0.4 m beside lane A; cross edges to the places either side too,
    # as a dense map has them
    tmap.metric_pose = np.array([[i, 0.0, 0.0] for i in range(10)] + [[i, 0.4, 0.0] for i in range(10)], np.float32)
    extra = [[10 + i, j] for i in range(10) for j in (i - 1, i + 1) if 0 <= j < 10]
    tmap.edges = np.concatenate([tmap.edges, np.array(extra)])
    tmap.weights = np.concatenate([tmap.weights, np.full(len(extra), 0.5, np.float32)])
    tmap.kinds = np.concatenate([tmap.kinds, np.full(len(extra), CROSS, np.uint8)])
    poses = tmap.metric_pose
    positions = {}
    for with_poses in (True, False):  # without: the window and V place the robot on its route
        tmap.metric_pose = poses if with_poses else None
        nav = BesideNavigator(StubModel(), tmap, NavigationConfig(window=1, v_reached=-1.0),
                              None)
        nav.reset(rate_hz=5.0)
        nav.set_goal(frame_at(9, 0))
        nav.decide(frame_at(0, 0))  # localized on B's node 11: the route starts there
        positions[with_poses] = []
        for x in (1, 2, 3, 4):  # localized on B's node of place x + 1, the frame looking like place x
            nav.decide(frame_at(x, 0))
            positions[with_poses].append(nav.route[nav.position])
    # by the poses: A's node beside the localized one; by the window and V: the place behind it
    assert positions[True] == [2, 3, 4, 5]
    assert [node % 10 for node in positions[False]] == [1, 2, 3, 4]
