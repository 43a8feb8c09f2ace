"""Planners, the recovery cost and the navigator's decisions, on the stub model."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from navigation_stubs import StubModel, frame_at
from scaleframe_plugins.controllers.policy import PolicyController

from scaleframe.navigation.config import NavigationConfig, RecoveryConfig
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.recovery import Recovery, cost_terms
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import load_plugins

TARGET = torch.tensor([[1.0, -2.0], [0.5, 0.5], [-1.0, 0.0]])  # K = 3, U = 2


def quadratic(codes: torch.Tensor) -> torch.Tensor:
    return ((codes - TARGET) ** 2).sum(dim=(1, 2))


@pytest.mark.parametrize("name", ["mppi", "cem", "random"])
def test_each_planner_lowers_a_quadratic_cost_and_reports_its_candidates(name):
    planner = load_plugins(autoload=False).build("planner", name)
    plan = planner.plan(quadratic, horizon=3, code_dim=2, generator=torch.Generator().manual_seed(0))
    start = float(quadratic(torch.zeros(1, 3, 2))[0])  # 7.5 at the prior mean
    assert plan.codes.shape == (3, 2)
    assert plan.cost == pytest.approx(float(quadratic(plan.codes[None])[0]), rel=1e-5)
    assert plan.cost < (0.2 if name != "random" else 0.8) * start
    assert plan.candidate_codes.ndim == 3 and plan.candidate_costs.shape == (len(plan.candidate_codes),)


def test_planners_are_deterministic_for_a_seed():
    planner = load_plugins(autoload=False).build("planner", "mppi")
    a = planner.plan(quadratic, 3, 2, torch.Generator().manual_seed(4))
    b = planner.plan(quadratic, 3, 2, torch.Generator().manual_seed(4))
    assert torch.equal(a.codes, b.codes)


def test_cost_hinges_are_zero_when_constraints_hold_and_likely_codes_are_cheaper():
    model, cfg = StubModel(), RecoveryConfig(weight_aggressive=1.0, dtheta_min=0.25, subgoal_seconds=1.0)
    z_t = torch.tensor([1.0, 1.0])
    history = torch.stack([z_t, z_t])
    small = torch.full((1, 4, 2), 0.1)  # hops of 0.05 * sqrt(2): V about -0.14 >= V_loc
    huge = torch.full((1, 4, 2), 30.0)  # hops of 21 latent units: V = -42 per hop
    t_small = cost_terms(model, z_t, history, small, None, cfg, v_loc=-10.0)
    t_huge = cost_terms(model, z_t, history, huge, None, cfg, v_loc=-10.0)
    assert float(t_small.reach[0]) == 0.0
    assert float(t_huge.reach[0]) == pytest.approx(4 * (42.43 - 10.0), rel=1e-3)
    assert float(t_small.prior[0]) < float(t_huge.prior[0])  # -log p(u) grows with ||u||
    # novelty T(z_K) of the last subgoal: z_K = z_t + 0.5 * 4 * 0.1 = (1.2, 1.2)
    assert float(t_small.novelty[0]) == pytest.approx(2 * 1.2**2, rel=1e-5)
    # the policy turns toward (1.2, 1.2) - z at 0.05 rad/s per hop: |dtheta| < 0.25 costs the rest
    assert float(t_small.aggressive[0]) == pytest.approx(0.25 - 4 * 0.05, abs=1e-5)
    assert float(t_huge.aggressive[0]) == pytest.approx(0.0)


def line_map() -> TopologicalMap:
    lat = torch.tensor([[float(i), 0.0] for i in range(10)])
    edges = np.array([[i, i + 1] for i in range(9)] + [[i + 1, i] for i in range(9)])
    return TopologicalMap(lat, np.arange(10), np.zeros(10, np.int64), np.zeros((10, 3), np.float32), None,
                          edges, np.full(len(edges), 2.0, np.float32))


def navigator(recover: bool) -> Navigator:
    model = StubModel()
    planner = load_plugins(autoload=False).build("planner", "mppi")
    recovery = Recovery(model, planner, RecoveryConfig(), v_loc=-10.0) if recover else None
    nav = Navigator(model, line_map(), NavigationConfig(window=2, v_reached=-1.0, recover_after_frames=1), recovery)
    nav.set_goal(frame_at(9, 0))
    return nav


def test_navigator_drives_toward_the_next_waypoint_on_the_route():
    nav = navigator(recover=True)
    d = nav.decide(frame_at(2, 0))
    assert d.mode == "navigate" and d.localization.node == 2
    assert d.route[:3] == (2, 3, 4) and d.waypoint == 3
    assert d.action[0] > 0 and abs(d.action[1]) < 1e-6  # straight on toward (3, 0)


def test_lost_robot_recovers_toward_familiar_latents_and_is_localized_again():
    nav = navigator(recover=True)
    nav.decide(frame_at(2, 0))
    lost = nav.decide(frame_at(2, 9))  # 9 latent units off the map: V = -18 < V_loc
    assert lost.mode == "recover" and lost.localization.lost and lost.recovery is not None
    # anti-novelty pulls the imagined subgoal toward the origin: the action points back down
    assert float(lost.recovery.subgoals[-1, 1]) < 9.0 and lost.action[1] < 0
    back = nav.decide(frame_at(3, 1))
    # localized again, at the node it left or the next one (the belief moves on within a frame or two)
    assert back.mode == "navigate" and back.recovered and back.localization.node in (2, 3)


def test_without_recovery_a_lost_robot_takes_its_best_node_anyway():
    nav = navigator(recover=False)
    d = nav.decide(frame_at(5, 9))
    assert d.localization.lost and d.mode == "navigate" and d.localization.node == 5


def test_arrival_at_the_goal_node_stops_the_robot():
    nav = navigator(recover=True)
    d = nav.decide(frame_at(9, 0))
    assert d.mode == "arrived" and not d.action.any()


def test_a_robot_localized_on_a_dead_end_routes_from_the_same_place_on_a_trajectory_that_leads_on():
    # trajectory 0 (nodes 0-4) leads to the goal at node 4; trajectory 1 (nodes 5-9) drove the same
    # stretch 0.3 latent units beside it and joins nothing
    lat = torch.tensor([[float(i), 0.0] for i in range(5)] + [[float(i), 0.3] for i in range(5)])
    traj = np.array([0] * 5 + [1] * 5)
    edges = np.array([[i, i + 1] for i in range(4)] + [[i + 1, i + 2] for i in range(4, 8)])
    tmap = TopologicalMap(lat, np.arange(10), traj, np.zeros((10, 3), np.float32), None, edges,
                          np.full(len(edges), 2.0, np.float32))
    nav = Navigator(StubModel(), tmap, NavigationConfig(window=1, v_reached=-1.0), None)
    nav.set_goal(frame_at(4, 0))
    d = nav.decide(frame_at(1, 0.3))
    assert d.localization.node == 6  # the dead end's node is where the robot is best localized
    assert d.route[:4] == (1, 2, 3, 4) and d.waypoint == 2


def test_the_stub_model_is_a_deployed_model_and_a_zero_weight_drops_the_novelty_term():
    from scaleframe.interfaces import DeployedModel

    assert isinstance(StubModel(), DeployedModel)
    z_t = torch.tensor([1.0, 1.0])
    codes = torch.full((1, 4, 2), 0.1)
    off = cost_terms(StubModel(), z_t, torch.stack([z_t, z_t]), codes, None, RecoveryConfig(weight_novelty=0.0), -10.0)
    assert float(off.novelty[0]) == 0.0 and off.weighted(RecoveryConfig(weight_novelty=0.0), 0)["novelty"] == 0.0


class GroundPolicy(PolicyController):
    """The value function's policy with a ground model: a stub frame's ground novelty is how far
    beside the line of nodes it was taken (its second latent coordinate)."""

    def ground_novelty(self, rgb: np.ndarray) -> float:
        return float(rgb[..., 1].mean()) / 10.0


def ground_gated(recover: bool = True) -> Navigator:
    tmap = line_map()
    tmap.rgb = np.stack([frame_at(i, 0.1 * (i % 3)) for i in range(10)])  # nodes' ground novelty 0, 0.1, 0.2
    model = StubModel()
    recovery = None
    if recover:
        recovery = Recovery(model, load_plugins(autoload=False).build("planner", "mppi"), RecoveryConfig(), -10.0)
    cfg = NavigationConfig(window=2, v_reached=-1.0, lost_ground_quantile=0.9, recover_after_frames=1)
    nav = Navigator(model, tmap, cfg, recovery, GroundPolicy())
    nav.set_goal(frame_at(9, 0))
    return nav


def test_the_ground_gate_finds_a_robot_lost_off_the_ground_the_data_drove_on():
    nav = ground_gated()
    # the nodes' ground novelty: 0, 0.1, 0.2, 0, ... (round(0.1 * 10) = 1 per unit); its 0.9 quantile
    expected = float(np.quantile([round(10 * 0.1 * (i % 3)) / 10 for i in range(10)], 0.9))
    assert nav.ground_threshold == pytest.approx(expected)
    off = nav.decide(frame_at(7, 0.5))  # V = -0.5: V alone counts it as localized
    assert off.localization.value >= -10.0
    assert off.localization.lost and off.localization.off_ground and off.mode == "recover"
    assert off.localization.ground == pytest.approx(0.5)
    back = nav.decide(frame_at(2, 0))
    assert not back.localization.lost and not back.localization.off_ground and back.mode != "recover"


def test_the_ground_gate_is_refused_in_one_line_without_a_ground_model_or_node_images():
    from scaleframe.errors import ConfigError

    cfg = NavigationConfig(lost_ground_quantile=0.98)
    with pytest.raises(ConfigError, match="ground_novelty.*--controller pose"):
        Navigator(StubModel(), line_map(), cfg, None)  # the policy controller models no ground
    with pytest.raises(ConfigError, match="node images"):
        Navigator(StubModel(), line_map(), cfg, None, GroundPolicy())
    assert Navigator(StubModel(), line_map(), NavigationConfig(), None).ground_threshold is None


def test_a_novelty_estimator_orders_of_magnitude_off_the_cost_s_scale_is_named_with_the_weight_to_set():
    from scaleframe.navigation.recovery import novelty_scale_warning

    assert novelty_scale_warning("rnd", torch.tensor([14.0, 22.0, 33.0]), 1.0) is None  # the default RND's
    assert novelty_scale_warning("knn", torch.tensor([11.0, 13.0, 15.0]), 1.0) is None  # tens: as the cost's terms
    tiny = novelty_scale_warning("ensemble", torch.full((5,), 0.001), 1.0)
    assert tiny is not None and "'ensemble' scores the latents it was fitted on 0.001 (median)" in tiny
    assert "hardly count" in tiny and "recovery.weight_novelty (now 1) to about 2.2e+04" in tiny
    huge = novelty_scale_warning("big", torch.full((5,), 5e4), 2.0)
    assert huge is not None and "decide alone" in huge and "to about 0.00088" in huge


class CheckingPolicy(PolicyController):
    """The value function's policy with an obstacle check that stops every command it is given."""

    def __init__(self) -> None:
        super().__init__()
        self.given: list[np.ndarray] = []

    def cleared(self, rgb: np.ndarray, odom, action: np.ndarray) -> np.ndarray:
        self.given.append(np.array(action))
        return np.zeros(2, np.float32)


def test_recoverys_command_goes_through_the_controllers_obstacle_check():
    model = StubModel()
    planner = load_plugins(autoload=False).build("planner", "mppi")
    checking = CheckingPolicy()
    nav = Navigator(model, line_map(), NavigationConfig(window=2, v_reached=-1.0, recover_after_frames=1),
                    Recovery(model, planner, RecoveryConfig(), v_loc=-10.0), controller=checking)
    nav.set_goal(frame_at(9, 0))
    nav.decide(frame_at(2, 0))
    lost = nav.decide(frame_at(2, 9), odom=np.zeros(3))
    assert lost.mode == "recover" and len(checking.given) == 1
    np.testing.assert_array_equal(checking.given[0], lost.recovery.action.numpy())  # the planner's command
    assert not lost.action.any()  # what the check returned is what the robot drives


def test_recovery_begins_once_the_robot_has_been_lost_a_few_frames_in_a_row():
    """A lost frame or two drive on from the best node, as without recovery (the localization's
    flicker); the third lost frame in a row recovers; a localized frame starts the count again."""
    model = StubModel()
    planner = load_plugins(autoload=False).build("planner", "mppi")
    nav = Navigator(model, line_map(), NavigationConfig(window=2, v_reached=-1.0),
                    Recovery(model, planner, RecoveryConfig(), v_loc=-10.0))
    assert nav.config.recover_after_frames == 3
    nav.set_goal(frame_at(9, 0))
    nav.decide(frame_at(2, 0))
    modes = [nav.decide(frame_at(2, 9)).mode for _ in range(3)]
    assert modes == ["navigate", "navigate", "recover"]
    assert nav.decide(frame_at(2, 0)).mode == "navigate"  # localized: the count starts again
    assert nav.decide(frame_at(2, 9)).mode == "navigate"
