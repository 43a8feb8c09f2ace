"""The diagnostic rows (oracles): refused off simulation, oracle-drive on a map of the world's own
route, the corridor rule that leaves a wormhole unrepaired, labelled methods, the table's blocks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from navigation_stubs import StubModel, StubWorld, frame_at
from scaleframe_plugins.controllers.pose import PoseController, PoseControllerConfig
from scaleframe_plugins.methods.oracles import (
    OracleDriveConfig,
    OracleGoalConfig,
    OracleLocalizeConfig,
    OraclePoseConfig,
    OraclePoseMapConfig,
)

from scaleframe.cli import main
from scaleframe.commands.eval_cmd import _per_method, parse_methods
from scaleframe.errors import ConfigError
from scaleframe.evaluation.metrics import paired_all, summarize
from scaleframe.evaluation.oracles import (
    GIVE_WAY_CLEARANCE_M,
    CorridorPlanner,
    DrivePlan,
    GiveWay,
    NodeTruth,
    footprint_distance,
    oracle_navigator,
)
from scaleframe.evaluation.report import DIAGNOSTICS_TITLE, table_markdown
from scaleframe.evaluation.runner import map_diagnostics
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.pose_graph import compose, inverse
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.navigation.trial import run_trial
from scaleframe.plugins import load_plugins


def chain_map(xy: np.ndarray, extra_edges: tuple[tuple[int, int], ...] = ()) -> TopologicalMap:
    """Nodes at ``xy [M, 2]`` facing the next one, joined in order (both ways), plus ``extra_edges``;
    each edge costs its length; latents are the positions (the stub model's)."""
    d = np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))
    yaw = np.arctan2(d[:, 1], d[:, 0])
    m = len(xy)
    edges = np.array([[i, i + 1] for i in range(m - 1)] + [[i + 1, i] for i in range(m - 1)] + list(extra_edges))
    weights = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1).astype(np.float32)
    return TopologicalMap(latents=torch.tensor(xy, dtype=torch.float32), frames=np.arange(m),
                          trajectory=np.zeros(m, np.int64), odom=np.zeros((m, 3), np.float32),
                          gt_pose=np.column_stack([xy, yaw]).astype(np.float32), edges=edges.astype(np.int64),
                          weights=weights)


def along(points: np.ndarray, spacing: float = 1.0) -> np.ndarray:
    """Points every ``spacing`` m along a polyline."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.append(np.arange(0.0, arc[-1], spacing), arc[-1])
    return np.column_stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])])


class Grid:
    """A 0.25 m occupancy grid over [0, 20] x [0, 10] m, everything free but ``walls`` (x0, y0, x1, y1)."""

    def __init__(self, walls: tuple[tuple[float, float, float, float], ...] = ()) -> None:
        self.res = 0.25
        rows, cols = np.mgrid[0:40, 0:80]
        x, y = (cols + 0.5) * self.res, (rows + 0.5) * self.res
        self.free = np.ones((40, 80), bool)
        for x0, y0, x1, y1 in walls:
            self.free &= ~((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
        self.paths = self.free.copy()

    def to_world(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.stack([(np.asarray(cols) + 0.5) * self.res, (np.asarray(rows) + 0.5) * self.res], -1)

    def is_free(self, xy) -> bool:
        return bool(self.free[int(xy[1] / self.res), int(xy[0] / self.res)])

    def on_path(self, xy) -> bool:
        return self.is_free(xy)


# -- refused where there is no ground truth ---------------------------------------------------------------


def test_an_oracle_is_refused_on_the_real_robot_in_one_line_before_it_is_built(monkeypatch, capsys, tmp_path):
    def never(*args, **kwargs):
        raise AssertionError("the real robot's world was built")

    monkeypatch.setattr("scaleframe_worlds.scout_real.world.ScoutRealWorld", never)
    assert main(["run", "--method", "oracle-drive", "--world", "scout-real"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'oracle-drive'" in err and "not simulated" in err
    assert main(["eval", "--methods", "scale,oracle-localize", "--scenarios", "scout-real",
                 "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'oracle-localize'" in err and "ground truth" in err
    assert not (tmp_path / "e").exists()


def test_an_oracle_refuses_a_world_without_the_ground_truth_it_reads_and_a_map_without_gt_pose():
    world = StubWorld()
    tmap = chain_map(np.array([[float(i), 0.0] for i in range(10)]))
    with pytest.raises(ConfigError, match="is not an evaluation world"):
        oracle_navigator(OracleGoalConfig(), "oracle-goal", StubModel(), tmap, NavigationConfig(), None, object(),
                         "robot", "m.h5")
    world.ground_truth = frozenset({"pose"})
    with pytest.raises(ConfigError, match="reads the ground truth occupancy"):
        oracle_navigator(OracleDriveConfig(), "oracle-drive", StubModel(), tmap, NavigationConfig(), None, world,
                         "stub", "m.h5")
    tmap.gt_pose = None
    with pytest.raises(ConfigError, match=r"map m\.h5 has none \(gt_pose\)"):
        oracle_navigator(OracleGoalConfig(), "oracle-goal", StubModel(), tmap, NavigationConfig(), None, world,
                         "stub", "m.h5")


# -- true nodes, and the oracles that keep the method's controller ------------------------------------------


def test_the_true_node_is_the_nearest_facing_the_same_way_unless_another_is_much_nearer():
    gt = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, math.pi], [5.0, 0.0, math.pi]])
    truth = NodeTruth(gt, heading_tolerance_rad=0.7, heading_slack_m=2.0)
    assert truth.nearest((0.4, 0.0, math.pi)) == 1  # the nearest, facing its way
    assert truth.nearest((0.4, 0.0, 0.0)) == 0  # facing the other way: the one 0.4 m off that faces its way
    assert truth.nearest((4.0, 0.0, 0.0)) == 2  # nothing facing its way within the slack: the nearest
    assert truth.start_node((0.4, 0.0, math.pi), np.array([True, False, False])) == 0  # the routable one near


def test_the_true_goal_node_is_the_nearest_one_a_route_reaches_within_a_metre():
    # nodes 0-4 along x (one trajectory, forward only), and node 5 beside node 4's place, nearest the
    # goal but on a trajectory nothing routes to from the start
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [4.4, 0.1]])
    gt = np.column_stack([xy, np.zeros(6)]).astype(np.float32)
    edges = np.array([[i, i + 1] for i in range(4)])
    tmap = TopologicalMap(torch.tensor(xy, dtype=torch.float32), np.arange(6), np.array([0, 0, 0, 0, 0, 1]),
                          np.zeros((6, 3), np.float32), gt, edges, np.ones(4, np.float32))
    truth = NodeTruth(gt.astype(np.float64), heading_tolerance_rad=0.7, heading_slack_m=2.0)
    assert truth.nearest((4.5, 0.0, 0.0)) == 5
    node, field = truth.goal_node((4.5, 0.0, 0.0), (0.0, 0.0, 0.0), tmap)
    assert node == 4 and field.goal == 4 and field.route(0) == [0, 1, 2, 3, 4]
    # no node a route reaches within the radius: the nearest, and its field
    node, field = truth.goal_node((4.5, 0.0, 0.0), (0.0, 0.0, 0.0), tmap, radius_m=0.3)
    assert node == 5 and not field.reachable(0)


def test_oracle_localize_and_oracle_goal_put_in_only_their_truth():
    world = StubWorld()
    world.reset(options={"start": (2.0, 0.0, 0.0), "goal": (9.0, 0.0, 0.0)})
    tmap = chain_map(np.array([[float(i), 0.0] for i in range(10)]))
    goal_only = oracle_navigator(OracleGoalConfig(), "oracle-goal", StubModel(), tmap, NavigationConfig(), None,
                                 world, "stub", "m")
    goal_only.reset()
    loc = goal_only.set_goal(frame_at(3.0, 0.0))  # an image that looks like node 3: the truth says node 9
    assert loc.node == 9 and goal_only.goal_node == 9 and loc.searched == "given"
    assert goal_only.localize(goal_only.model.encode(frame_at(5.0, 0.0)[None])[0]).node == 5  # its own
    # SCALE's navigation (lost off the ground the data drove on): the truth is never lost, so the
    # gate is not built, whatever the controller (here the policy, which models no ground)
    truth = oracle_navigator(OracleLocalizeConfig(), "oracle-localize", StubModel(), tmap,
                             NavigationConfig(lost_ground_quantile=0.99), None, world, "stub", "m")
    assert truth.ground_threshold is None
    truth.reset()
    truth.set_goal(frame_at(3.0, 0.0))
    loc = truth.localize(truth.model.encode(frame_at(7.0, 0.0)[None])[0])  # the frame says 7, the robot is at 2
    assert (loc.node, loc.lost, loc.searched) == (2, False, "truth") and loc.value == pytest.approx(-2.0 * 5)
    assert truth.planned_route(frame_at(7.0, 0.0))[:2] == (2, 3)
    result = run_trial(world, truth, load_plugins(autoload=False).hook, {"start": (2.0, 0.0, 0.0),
                                                                         "goal": (9.0, 0.0, 0.0)}, 0)
    assert result.success and result.recoveries == 0


def test_oracle_pose_drives_the_pose_controller_on_the_true_target_poses_and_refuses_others():
    world = StubWorld()
    world.reset(options={"start": (2.0, 0.0, 0.0), "goal": (9.0, 0.0, 0.0)})
    tmap = chain_map(np.array([[float(i), 0.0] for i in range(10)]))
    controller = PoseController(PoseControllerConfig(latent_dim=2, avoid_obstacles=False))
    nav = oracle_navigator(OraclePoseConfig(), "oracle-pose", StubModel(), tmap, NavigationConfig(), None, world,
                           "stub", "m", controller=controller)
    assert np.allclose(nav.true_relative_poses([4, -1]), [[2.0, 0.0, 0.0], [7.0, 0.0, 0.0]])
    nav.reset()
    nav.set_goal(frame_at(3.0, 0.0))
    decision = nav.decide(frame_at(7.0, 0.0))  # the frame looks like node 7: the controller never reads it
    assert decision.control is not None and decision.control["target_dy"] == pytest.approx(0.0, abs=1e-9)
    assert decision.control["target_dx"] == pytest.approx(float(tmap.gt_pose[decision.waypoint, 0]) - 2.0)
    result = run_trial(world, nav, load_plugins(autoload=False).hook, {"start": (2.0, 0.0, 0.0),
                                                                       "goal": (9.0, 0.0, 0.0)}, 0)
    assert result.success
    with pytest.raises(ConfigError, match="oracle-pose needs a controller that estimates") as err:
        oracle_navigator(OraclePoseConfig(), "oracle-pose", StubModel(), tmap, NavigationConfig(), None, world,
                         "stub", "m")  # the value function's own policy estimates nothing
    assert "\n" not in str(err.value)


def test_oracle_pose_on_the_maps_poses_registers_the_true_pose_at_the_robots_node():
    world = StubWorld()
    world.reset(options={"start": (2.3, 0.2, 0.1), "goal": (9.0, 0.0, 0.0)})
    tmap = chain_map(np.array([[float(i), 0.0] for i in range(10)]))
    controller = PoseController(PoseControllerConfig(latent_dim=2, avoid_obstacles=False))
    with pytest.raises(ConfigError, match="needs a map with a pose graph") as err:
        oracle_navigator(OraclePoseMapConfig(), "oracle-pose-map", StubModel(), tmap, NavigationConfig(), None,
                         world, "stub", "m", controller=controller)
    assert "\n" not in str(err.value)
    # the pose graph: the truth turned a quarter and moved (its own frame), node 5 a metre off to the left,
    # and a second part of the map (node 8 on) in a frame of its own 100 m away
    gt = np.asarray(tmap.gt_pose, np.float64)
    graph = np.column_stack([-gt[:, 1] + 50.0, gt[:, 0] - 7.0, gt[:, 2] + math.pi / 2])
    graph[5, :2] += (-1.0, 0.0)  # the graph's -x is the truth's +y: a metre to the chain's left
    graph[8:, 0] += 100.0
    tmap.metric_pose = graph.astype(np.float32)
    nav = oracle_navigator(OraclePoseMapConfig(), "oracle-pose-map", StubModel(), tmap, NavigationConfig(),
                           None, world, "stub", "m", controller=controller)
    truth = nav.true_relative_poses([2, 3, 5, 8, -1])
    seen = nav.map_relative_poses([2, 3, 5, 8, -1])
    assert np.allclose(seen[[0, 1, 3, 4]], truth[[0, 1, 3, 4]], atol=1e-5)  # a rigid frame changes nothing
    robot = np.asarray(world.pose(), np.float64)
    off = compose(inverse(robot), np.array([5.0, 1.0, 0.0]))  # node 5 where the pose graph has it
    assert np.allclose(seen[2], off, atol=1e-5) and not np.allclose(seen[2], truth[2], atol=0.5)
    nav.reset()
    nav.set_goal(frame_at(3.0, 0.0))
    result = run_trial(world, nav, load_plugins(autoload=False).hook, {"start": (2.0, 0.0, 0.0),
                                                                       "goal": (9.0, 0.0, 0.0)}, 0)
    assert result.success


# -- the geometric driver ---------------------------------------------------------------------------------


def test_the_corridor_rule_goes_around_a_wall_but_never_repairs_a_wormhole():
    a, b = np.array([2.0, 5.0]), np.array([18.0, 5.0])
    # a wall across the segment with a gap 1.5 m beside it: the leg goes through the gap, clear of the wall
    planner = CorridorPlanner(Grid(walls=((9.5, 0.0, 10.5, 3.0), (9.5, 4.0, 10.5, 10.0))), 2.5, 0.25)
    leg = planner.leg(a, b)
    assert leg is not None and np.allclose(leg[0], a) and np.allclose(leg[-1], b)
    assert all(planner.free[planner.cell(p)] for p in leg)
    assert max(abs(p[1] - 3.5) for p in leg if 9.5 <= p[0] <= 10.5) < 0.5  # through the gap at y 3-4
    # the gap 4 m beside the segment is outside its corridor: no leg, so the hop is driven straight
    walled = CorridorPlanner(Grid(walls=((9.5, 0.0, 10.5, 0.5), (9.5, 1.5, 10.5, 10.0))), 2.5, 0.25)
    assert walled.leg(a, b) is None
    plan = DrivePlan(walled, np.array([[1.0, 5.0], a, b, [19.0, 5.0]]))
    assert plan.straight == [2] and plan.straight_m == pytest.approx(16.0)
    hop = plan.points[plan.leg == 2]
    assert np.allclose(hop[:, 1], 5.0) and np.allclose(hop[-1], b)  # straight through the wall
    # with a wider corridor the same hop finds the gap: the rule, not the grid, leaves it unrepaired
    assert CorridorPlanner(Grid(walls=((9.5, 0.0, 10.5, 0.5), (9.5, 1.5, 10.5, 10.0))), 5.0, 0.25).leg(a, b) is not None


def test_a_blocked_node_is_passed_beside_and_a_short_hop_is_kept():
    planner = CorridorPlanner(Grid(walls=((9.0, 4.0, 11.0, 6.0),)), 2.5, 0.25)
    leg = planner.leg(np.array([5.0, 5.0]), np.array([10.0, 5.0]))  # the node lies under an obstacle
    assert leg is not None and not planner.free[planner.cell(np.array([10.0, 5.0]))]
    assert planner.free[planner.cell(leg[-1])] and math.dist(leg[-1], (10.0, 5.0)) <= 1.5
    assert len(planner.leg(np.array([5.0, 5.0]), np.array([5.1, 5.0]))) == 2


def test_oracle_drive_reaches_the_goal_on_a_map_of_the_worlds_route_around_novel_obstacles():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    world = ScoutMiniEnv("garden", scale=0.4, image_size=16)
    try:
        world.reset(seed=5, options={"difficulty": "easy"})
        route = world.route
        tmap = chain_map(along(route.waypoints))
        # a wormhole edge from the start to a node far down the route, cheaper than the way there
        tmap.edges = np.vstack([tmap.edges, [[0, tmap.num_nodes - 2]]])
        tmap.weights = np.append(tmap.weights, np.float32(1e-3))
        nav = oracle_navigator(OracleDriveConfig(), "oracle-drive", StubModel(), tmap, NavigationConfig(), None,
                               world, "garden", "synthetic")
        options = {"start": route.start, "goal": route.goal, "obstacles": 2, "max_steps": 600}
        hook = load_plugins(autoload=False).hook
        # the route takes the wormhole: the oracle drives what the map says, node by node
        world.reset(seed=5, options=options)
        nav.reset()
        nav.set_goal(world.render_at(route.goal))
        assert nav.oracle_route == (0, tmap.num_nodes - 2, tmap.num_nodes - 1)
        # without it, the route's nodes in order, around the two obstacles placed on it, to the goal
        tmap.edges, tmap.weights = tmap.edges[:-1], tmap.weights[:-1]
        # with SCALE's navigation settings (the ground gate too, which a robot on true localization never needs)
        nav = oracle_navigator(OracleDriveConfig(), "oracle-drive", StubModel(), tmap,
                               NavigationConfig(lost_ground_quantile=0.99), None, world, "garden", "synthetic")
        assert nav.ground_threshold is None
        result = run_trial(world, nav, hook, options, 5)
        assert len(world.obstacles) == 2 and world.occupancy is not world.grid
        assert nav.oracle_route == tuple(range(tmap.num_nodes))
        assert result.success, (result.reason, result.final_distance_m)
        # a map whose last node stops short of the goal: the drive ends at that node, the goal node,
        # not at the goal's pose (the map gives no more than its nodes)
        short = chain_map(along(route.waypoints)[:-1])
        nav_short = oracle_navigator(OracleDriveConfig(), "oracle-drive", StubModel(), short, NavigationConfig(),
                                     None, world, "garden", "synthetic")
        world.reset(seed=5, options={**options, "obstacles": 0})
        nav_short.reset()
        nav_short.set_goal(world.render_at(route.goal))
        end = nav_short.drive_plan.points[-1]
        np.testing.assert_allclose(end, short.gt_pose[nav_short.goal_node, :2], atol=1e-6)
        assert math.dist(end, route.goal[:2]) > 0.1
        assert result.distance_m < 1.5 * route.length + 3.0
        # off the path at the start (active initialization): the first leg is planned as well
        off = (route.start[0], route.start[1], route.start[2] + 2.5)
        result = run_trial(world, nav, hook, {**options, "start": off, "obstacles": 0}, 6)
        assert result.success, (result.reason, result.final_distance_m)
    finally:
        world.close()


class Bus:
    """A 10 x 2.5 m vehicle driving +x along y = 5 at 4 m/s, its front at x = ``front`` now."""

    def __init__(self, front: float) -> None:
        self.front = front

    def movers(self, ahead_s) -> np.ndarray:
        t = np.asarray(ahead_s, np.float64)
        out = np.zeros((len(t), 1, 5))
        out[:, 0, 0], out[:, 0, 1], out[:, 0, 3], out[:, 0, 4] = self.front - 5.0 + 4.0 * t, 5.0, 5.0, 1.25
        return out


def test_footprint_distance_is_zero_inside_and_the_gap_outside_a_turned_footprint():
    movers = np.array([[[0.0, 0.0, math.pi / 2, 5.0, 1.0]]])  # 10 m long along y, 2 m wide
    points = np.array([[0.5, 4.0], [3.0, 0.0], [0.0, 8.0], [4.0, 9.0]])
    d = footprint_distance(np.repeat(movers, 4, 0), points)[:, 0]
    np.testing.assert_allclose(d, [0.0, 2.0, 3.0, 5.0], atol=1e-9)


def test_oracle_drive_steps_off_the_line_of_a_vehicle_coming_at_it_and_drives_on_once_it_has_passed():
    grid = Grid()
    bus = Bus(front=2.0)
    way = GiveWay(bus, lambda: grid, dt=0.1)
    robot = np.array([10.0, 5.0])
    ahead = robot + np.array([[0.25 * k, 0.0] for k in range(1, 25)])
    # the bus will come over where the robot stands: it steps off the bus's line, to a free place
    aside = way.target(robot, ahead)
    assert aside is not None and grid.is_free(aside)
    assert abs(aside[1] - 5.0) >= 1.25 + GIVE_WAY_CLEARANCE_M and abs(aside[0] - robot[0]) < 1e-9
    # standing there, it waits while the bus goes by along the way it would drive on ...
    for front in np.arange(2.4, 19.0, 0.4):  # its rear reaches the robot's way ahead at about 20
        bus.front = front
        assert way.target(aside, ahead) is not None
    # ... and once the bus has passed and nothing has come near for a second, it drives on
    bus.front = 60.0
    results = [way.target(aside, ahead) for _ in range(10)]
    assert all(r is not None for r in results[:9]) and results[-1] is None
    # nothing near: no give-way at all
    assert GiveWay(Bus(front=-200.0), lambda: grid, dt=0.1).target(robot, ahead) is None


def test_oracle_drive_waits_for_a_vehicle_crossing_its_path_ahead_without_leaving_its_place():
    grid = Grid()
    way = GiveWay(Bus(front=4.0), lambda: grid, dt=0.1)
    robot = np.array([12.0, 1.0])  # beside the bus's line, heading across it
    ahead = robot + np.array([[0.0, 0.25 * k] for k in range(1, 25)])
    target = way.target(robot, ahead)
    assert target is not None and np.allclose(target, robot)


# -- rows, labels and tables ------------------------------------------------------------------------------


def test_labelled_methods_parse_and_name_their_assets():
    known = ["scale", "oracle-drive", "ving"]
    labels, components = parse_methods("scale, oracle-drive,oracle-drive-oldmap=oracle-drive", known)
    assert labels == ["scale", "oracle-drive", "oracle-drive-oldmap"]
    assert components == {"scale": "scale", "oracle-drive": "oracle-drive", "oracle-drive-oldmap": "oracle-drive"}
    maps = _per_method(["new.h5", "oracle-drive-oldmap=old.h5"], labels, "--map")
    assert maps == {"scale": "new.h5", "oracle-drive": "new.h5", "oracle-drive-oldmap": "old.h5"}
    for text, message in (("scale,oops=nothing", "no method named 'nothing'"), ("a=scale,a=ving", "named twice"),
                          ("ving=scale", "another method's name"), ("bad label=scale", "a label is"),
                          (",", "empty")):
        with pytest.raises(ConfigError, match=message):
            parse_methods(text, known)
    with pytest.raises(ConfigError, match="not in --methods"):
        _per_method(["oracle-drive-old=old.h5"], labels, "--map")


def row(method: str, i: int, success: bool, condition: str, diagnostic: str | None = None, **extra) -> dict:
    return {"method": method, "component": extra.pop("component", method), "diagnostic": diagnostic,
            "trial_id": f"garden/easy/{i:02d}", "scenario": "garden", "difficulty": "easy", "condition": condition,
            "success": success, "reason": "goal" if success else "collision", "distance_until_intervention_m": 10.0,
            "spl": float(success), "right_place_share": 0.5, "route_longest_hop_m": 3.0, "goal_node_m": 0.4,
            "route_reaches_goal": True, **extra}


def test_the_table_splits_every_row_by_condition_and_puts_diagnostics_below_a_rule():
    conditions = ["nominal", "nominal", "unseen_lighting", "obstacles", "active_init"]
    rows = [row("scale", i, i < 2, c) for i, c in enumerate(conditions)]
    rows += [row("oracle-drive", i, i != 3, c, "drive", collided_with="bus") for i, c in enumerate(conditions)]
    rows += [row("old", i, i == 0, c, "drive", component="oracle-drive", route_reaches_goal=i != 4)
             for i, c in enumerate(conditions)]
    summary = summarize(rows)
    assert summary["scale"]["conditions"]["nominal"] == {"success": 2, "trials": 2}
    assert summary["old"]["no_route"] == 1 and summary["old"]["diagnostic"] == "drive"
    table = table_markdown(summary, ["scale", "oracle-drive", "old"], ["garden"], ["easy"], "T")
    methods, _, diagnostics = table.partition("\n---\n")
    assert "| SCALE w/ recovery | 2/5 | 0.40 | 10.0 | 0.40 |" in methods and "oracle" not in methods
    assert "| Method | nominal | unseen_lighting | obstacles | active_init |" in methods
    assert "| SCALE w/ recovery | 2/2 | 0/1 | 0/1 | 0/1 | 0.50 | 3.0 | 0.4 | 0 | collision 3, goal 2 |" in methods
    assert f"## {DIAGNOSTICS_TITLE}" in diagnostics
    assert "| oracle-drive (diagnostic: the map) | 4/5 | 0.80 |" in diagnostics
    # what the collisions hit, where the rows say
    assert summary["oracle-drive"]["collided_with"] == {"bus": 1} and summary["scale"]["collided_with"] == {}
    assert "| goal 4, collision 1 (bus 1) |" in diagnostics
    assert "| old (oracle-drive) | 1/2 | 0/1 | 0/1 | 0/1 | 0.50 | 3.0 | 0.4 | 1 | collision 4, goal 1 |" in diagnostics
    # never paired with the methods
    assert set(paired_all(rows + [row("ving", 0, True, "nominal")], 200)) == {"scale__vs__ving", "ving__vs__scale"}


def test_map_diagnostics_read_the_frames_the_route_and_the_goal_node():
    tmap = chain_map(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [12.0, 0.0]]))
    records = [{"pose": (0.5, 0.0, 0.0), "node": 0, "mode": "navigate"},  # taken at the start pose (0, 0)
               {"pose": (1.0, 0.0, 0.0), "node": 3, "mode": "navigate"},  # 11.5 m off
               {"pose": (1.5, 0.0, 0.0), "node": 1, "mode": "recover"},  # recovering: not localized
               {"pose": (2.0, 0.0, 0.0), "node": 1, "mode": "navigate"}]
    d = map_diagnostics(tmap, records, (0.0, 0.0, 0.0), (0, 1, 2, 3), 3, (11.0, 0.0, 0.0))
    assert d == {"right_place_share": 0.5, "route_longest_hop_m": 10.0, "route_reaches_goal": True,
                 "goal_node_m": 1.0}
    assert map_diagnostics(tmap, records, None, (0, 1), 3, (11.0, 0.0, 0.0))["route_reaches_goal"] is False
    tmap.gt_pose = None
    assert set(map_diagnostics(tmap, records, None, (0,), 3, (0, 0, 0)).values()) == {None}


def test_the_oracles_share_scales_bundle_and_map_when_an_evaluation_makes_them():
    from scaleframe.config import load_config
    from scaleframe.evaluation.pipeline import training_key

    pm = load_plugins()
    keys = {m: training_key(load_config(pm, selections={"method": m}))
            for m in ("scale", "oracle-drive", "oracle-localize", "oracle-goal")}
    assert len(set(keys.values())) == 1, keys
    assert load_config(pm, selections={"method": "oracle-drive"}).core.recovery.enabled is False
