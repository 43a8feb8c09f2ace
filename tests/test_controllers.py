"""The local controllers: swappable by name, refused without their weights, and the pose controller's
driving on a scaled-down garden (a waypoint behind, a parked car and a hedge in front).

The driving tests give the pose controller the true relative pose of its targets (a stand-in for
its network, which stage 4 trains and the bundle's held-out metrics measure), so that what they
test is the controller's own part: turning on the spot, pure pursuit, and not driving into what the
frame shows, from the frame's pixels alone.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from scaleframe_plugins.controllers.obstacles import (
    Camera,
    NavigationField,
    ObstacleMemory,
    ObstacleModel,
    blocked_points,
    familiar_points,
    to_odom,
    to_robot,
    unicycle,
)
from scaleframe_plugins.controllers.policy import PolicyController
from scaleframe_plugins.controllers.pose import (
    AVOID_GOAL_M,
    CHECK_S,
    LOOKAHEAD_M,
    PoseController,
    PoseControllerConfig,
    colour_statistics,
    ground_rows,
    near_rows,
)

from scaleframe.config import load_config
from scaleframe.deployment import deployed_controller
from scaleframe.errors import ConfigError
from scaleframe.interfaces import ControlInput, Controller
from scaleframe.navigation.pose_graph import compose
from scaleframe.plugins import get_plugin_manager

D = 8  # latent size of the stand-in


def test_methods_name_their_controllers_and_the_kind_is_swappable():
    pm = get_plugin_manager()
    assert {"pose", "policy"} <= set(pm.names("controller"))
    assert load_config(pm, selections={"method": "scale"})["controller"].name == "pose"
    assert load_config(pm, selections={"method": "scale-awr"})["controller"].name == "policy"
    assert load_config(pm, selections={"method": "ving"})["controller"].name == "policy"
    swapped = load_config(pm, selections={"method": "scale", "controller": "policy"})
    assert swapped["controller"].name == "policy"
    assert isinstance(PoseController(), Controller) and isinstance(PolicyController(), Controller)


def test_a_controller_with_weights_the_bundle_lacks_is_refused_in_one_line():
    pm = get_plugin_manager()
    old = SimpleNamespace(controller=None, config=None, path=Path("bundles/old"))  # trained before stage 4
    with pytest.raises(ConfigError) as err:
        deployed_controller(old, load_config(pm, selections={"method": "scale"}))
    message = str(err.value)
    assert "\n" not in message and "--stage 4 --resume" in message and "bundles/old" in message
    controller, note = deployed_controller(old, load_config(pm, selections={"method": "scale-awr"}))
    assert isinstance(controller, PolicyController) and note is None


def test_ground_points_and_projection_agree():
    cam = Camera(64, 69.0, 0.4, 0.2, 5.0)
    x, y = cam.ground(np.array([63.5, 48.0, 40.0]), np.array([32.0, 32.0, 10.0]))
    assert np.all(np.diff(x[:2]) > 0) and 0.3 < x[0] < 0.8  # lower in the frame is nearer
    assert y[2] > 0.0  # the left of the frame is the robot's left
    assert not np.isfinite(cam.ground(np.array([10.0]), np.array([32.0]))[0][0])  # above the horizon
    paths, heading = unicycle(np.array([[1.0, 0.0], [1.0, 1.0]]), 2.0, 4)
    assert np.allclose(paths[0, -1], [2.0, 0.0]) and paths[1, -1, 1] > 0.0 and math.isclose(heading[1], 2.0)
    assert near_rows(64, None) == range(4, 8) and near_rows(32, None) == range(2, 4)


class _TruthPose(PoseController):
    """The pose controller with its network replaced by the truth: a target latent holds the
    target's world (x, y) in its first two entries; the robot's pose is the world's."""

    def __init__(self, world, config: PoseControllerConfig) -> None:
        super().__init__(config)
        self.world = world

    def forward(self, z: torch.Tensor, z_node: torch.Tensor) -> torch.Tensor:
        x, y, yaw = self.world.pose()
        d = z_node[:, :2].double() - torch.tensor([x, y], dtype=torch.float64)
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        return torch.stack([dx, dy, torch.zeros_like(dx), torch.ones_like(dx)], -1).float()


def _targets(points: list[tuple[float, float]]) -> torch.Tensor:
    z = torch.zeros(len(points), D)
    z[:, :2] = torch.tensor(points)
    return z


def _step(obs, targets: torch.Tensor) -> ControlInput:
    ids = np.arange(len(targets))
    return ControlInput(obs["rgb"], torch.zeros(D), tuple(float(v) for v in obs["odom"]), targets, ids, None, None,
                        None, None, False, None, -3.0, 3)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def small_garden():
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory

    env = ScoutMiniEnv("garden", scale=0.2, image_size=64, pedestrians=0)
    samples = ScoutWorldFactory("garden").path_samples(ScoutWorldConfig(scale=0.2), 1.0)
    yield env, samples
    env.close()


def _on_path_pose(samples: np.ndarray, i: int) -> tuple[float, float, float]:
    x, y, dx, dy = samples[i]
    return float(x), float(y), math.atan2(dy, dx)


@pytest.mark.slow
def test_the_pose_controller_turns_on_the_spot_to_reach_a_waypoint_behind(small_garden):
    env, samples = small_garden
    start = _on_path_pose(samples, len(samples) // 2)
    obs, _ = env.reset(seed=0, options={"start": start})
    behind = (start[0] - 2.0 * math.cos(start[2]), start[1] - 2.0 * math.sin(start[2]))  # back along the path
    ctl = _TruthPose(env, PoseControllerConfig(latent_dim=D, avoid_obstacles=False))
    ctl.reset()
    actions = []
    for _ in range(60):
        out = ctl.act(_step(obs, _targets([env.pose()[:2], behind])))
        actions.append(out.action)
        obs, _, terminated, _, info = env.step(out.action)
        assert not info["collision"]
        if math.dist(env.pose()[:2], behind) < 0.5:
            break
    assert math.dist(env.pose()[:2], behind) < 0.5, env.pose()
    first = np.array(actions[:3])
    assert np.all(first[:, 0] == 0.0) and np.all(np.abs(first[:, 1]) > 1.0)  # it turned on the spot first


@pytest.mark.slow
def test_the_pose_controller_stops_short_of_a_parked_car_in_front(small_garden):
    env, samples = small_garden
    ctl = _fitted(env, samples, PoseControllerConfig(latent_dim=D, obstacle_reference=2000))
    start = _on_path_pose(samples, len(samples) // 3)
    ahead = lambda d: (start[0] + d * math.cos(start[2]), start[1] + d * math.sin(start[2]))  # noqa: E731
    car = (*ahead(3.0), start[2] + math.pi / 2, "car")  # across the path, 3 m on
    obs, _ = env.reset(seed=0, options={"start": start, "obstacles": [car]})
    ctl.reset()
    saw = 0.0
    for _ in range(40):
        out = ctl.act(_step(obs, _targets([env.pose()[:2], ahead(7.0)])))
        saw = max(saw, (out.info or {}).get("blocked_points", 0.0))
        obs, _, _, _, info = env.step(out.action)
        assert not info["collision"], ("drove into the car", env.pose())
    assert saw > 0  # the car was seen, in pixels, as ground the logs never showed


def _fitted(env, samples, config: PoseControllerConfig) -> _TruthPose:
    """The truth-pose controller with its obstacle model fitted on frames along the paths, both ways
    (what the logs show)."""
    env.reset(seed=0)
    poses = [_on_path_pose(samples, i) for i in range(len(samples))]
    poses += [(x, y, yaw + math.pi) for x, y, yaw in poses]
    ctl = _TruthPose(env, config)
    ctl.obstacles = ObstacleModel(config.obstacle_reference)
    ctl.obstacles.fit(np.stack([env.render_at(p) for p in poses]), near_rows(64, None), np.random.default_rng(0))
    return ctl


@pytest.mark.slow
@pytest.mark.parametrize("avoid", [True, False])
def test_the_pose_controller_stops_short_of_a_hedge_in_front(small_garden, avoid):
    """Facing a hedge 3 m from its middle with the waypoint beyond it: the controller does not drive
    into it (and without the obstacle check the same drive does: the test can fail)."""
    env, samples = small_garden
    ctl = _fitted(env, samples, PoseControllerConfig(latent_dim=D, obstacle_reference=2000, avoid_obstacles=avoid))
    hedge = env.layout.hedges[0]
    ang = next(a for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)
               if env.grid.is_free((hedge.x + 3.0 * math.cos(a), hedge.y + 3.0 * math.sin(a))))
    start = (hedge.x + 3.0 * math.cos(ang), hedge.y + 3.0 * math.sin(ang), ang + math.pi)
    beyond = (hedge.x - 3.0 * math.cos(ang), hedge.y - 3.0 * math.sin(ang))
    obs, _ = env.reset(seed=0, options={"start": start})
    ctl.reset()
    hit = False
    for _ in range(40):
        out = ctl.act(_step(obs, _targets([env.pose()[:2], beyond])))
        obs, _, _, _, info = env.step(out.action)
        hit = hit or bool(info["collision"])
        if hit:
            break
    assert hit is not avoid, ("drove into the hedge" if hit else "the unchecked drive missed the hedge", env.pose())


@pytest.mark.slow
def test_a_frame_under_unseen_lighting_is_brought_to_the_data_colours(small_garden):
    env, samples = small_garden
    poses = [_on_path_pose(samples, i) for i in range(0, len(samples), max(1, len(samples) // 40))]
    env.reset(seed=0, options={"lighting": "afternoon"})
    data = np.stack([env.render_at(p) for p in poses])
    ctl = PoseController(PoseControllerConfig(latent_dim=D))
    assert ctl.normalized(data[0]) is None  # a bundle without colour statistics never normalizes
    for name, value in zip(("rgb_mean", "rgb_std", "rgb_far"), colour_statistics(data), strict=True):
        getattr(ctl, name).copy_(torch.from_numpy(value))
    assert all(ctl.normalized(frame) is None for frame in data[:10])  # the data's own lighting
    env.reset(seed=0, options={"lighting": "dusk"})
    dusk = env.render_at(poses[3])
    fixed = ctl.normalized(dusk)
    assert fixed is not None
    ref = ctl.rgb_mean.numpy()
    assert np.abs(np.log(fixed.reshape(-1, 3).mean(0) / ref)).max() < 0.1 < np.abs(
        np.log(dusk.reshape(-1, 3).mean(0) / ref)).max()
    # a bundle trained before the colour statistics were kept loads, and never normalizes
    state = {k: v for k, v in ctl.state_dict().items() if not k.startswith("rgb_")}
    old = PoseController(PoseControllerConfig(latent_dim=D))
    old.load_state_dict(state)
    assert old.normalized(dusk) is None
    with pytest.raises(ValueError, match="normalize_quantile"):
        PoseControllerConfig(normalize_quantile=1.5)


def test_beside_an_obstacle_a_turn_on_the_spot_gives_way_to_a_clear_command_toward_the_target():
    """The target lies beyond an obstacle on the right (pursuit would turn on the spot to face it,
    and the obstacle check turn it away again): the controller drives on, clear of the obstacle;
    with nothing in the way it turns on the spot as pursuit says. (The ``arcs`` rule, where the
    field finds no way round; the field's own way round is tested below.)"""
    novelty = np.zeros((4, 8))
    novelty[1, 4:] = 10.0  # the right half of the frame blocked, about 1.1 m ahead
    step = ControlInput(np.zeros((64, 64, 3), np.uint8), torch.zeros(D), (0.0, 0.0, 0.0), torch.zeros(1, D),
                        np.zeros(1, np.int64), None, None, None, None, False, None, -3.0, 3)  # type: ignore[arg-type]
    goal = np.array([3.0, -3.0])  # ahead on the right, beyond the blocked points
    ctl = PoseController(PoseControllerConfig(latent_dim=D))
    ctl.reset()
    ctl.obstacles.novelty = lambda rgb, rows: novelty  # type: ignore[method-assign]
    ctl._field_command = lambda *args: None  # type: ignore[method-assign]
    v, w, count = ctl._avoid(step.rgb, step.odom, 0.0, -2.0, goal)
    assert count > 0 and v > 0.0  # it drives: a turn on the spot would face the obstacle again
    path = unicycle(np.array([[v, w]]), CHECK_S, 10)[0][0]
    blocked = ctl._blocked.update(ctl._t, np.empty((0, 2)), (0.0, 0.0, 0.0))
    assert np.hypot(*(path[:, None, :] - blocked[None]).transpose(2, 0, 1)).min() >= ctl.config.clearance_m
    assert np.hypot(*(goal - path[-1])) < np.hypot(*goal)  # and it gets nearer the target
    free = PoseController(PoseControllerConfig(latent_dim=D))
    free.reset()
    free.obstacles.novelty = lambda rgb, rows: np.zeros((4, 8))  # type: ignore[method-assign]
    assert free._avoid(step.rgb, step.odom, 0.0, -2.0, goal)[:2] == (0.0, -2.0)


def _drive_past_a_car(car: tuple[float, float, float, float], arcs_only: bool = False, steps: int = 150):
    """A kinematic robot on a straight route (nodes every metre to 8 m on) with a box ``car``
    (centre x, y; size along the route, across it) in the way, seen by a stand-in for the patch
    novelty: a patch is novel where its ray to the ground meets the box. Returns how it ended
    ("goal", "collision", "timeout"), the steps, and how often it reversed a turn on the spot.
    ``arcs_only``: the field never takes over (its fallback, the arcs' rule, alone)."""
    cx, cy, sx, sy = car
    ctl = PoseController(PoseControllerConfig(latent_dim=D))
    if arcs_only:
        ctl._field_command = lambda *args: None  # type: ignore[method-assign]
    ctl.reset()
    cam, rows = Camera(64, 69.0, 0.4, 0.2, 5.0), near_rows(64, None)
    pose = np.zeros(3)

    def inside(p: np.ndarray) -> np.ndarray:
        return (np.abs(p[..., 0] - cx) <= sx / 2) & (np.abs(p[..., 1] - cy) <= sy / 2)

    def novelty(rgb: np.ndarray, rows_: range) -> np.ndarray:
        r, c = np.meshgrid(np.arange(len(rows)), np.arange(8), indexing="ij")
        gx, gy = cam.ground((rows.start + r + 0.5) * 8.0, (c + 0.5) * 8.0)
        along = np.linspace(0.0, 1.0, 40)  # 40 points along each patch's ray to the ground
        ray = np.stack([np.minimum(gx, 30.0)[..., None] * along, gy[..., None] * along], -1)
        return np.where(inside(to_odom(ray.reshape(-1, 2), pose).reshape(ray.shape)).any(-1), 10.0, 0.0)

    ctl.obstacles.novelty = novelty  # type: ignore[method-assign]
    route = np.stack([np.arange(1.0, 8.01), np.zeros(8)], -1)
    reversals, last_turn = 0, 0.0
    for t in range(steps):
        xy = to_robot(route, pose)
        dist = np.hypot(*xy.T)
        passed = int(np.argmin(dist))
        k = next((i for i in range(passed, 8) if dist[i] >= LOOKAHEAD_M), 7)
        far = next((i for i in range(k, 8) if dist[i] >= AVOID_GOAL_M), 7)
        v, w = ctl._pursue(float(xy[k, 0]), float(xy[k, 1]), float(dist[-1]))
        step = ControlInput(np.zeros((64, 64, 3), np.uint8), torch.zeros(D), tuple(pose), torch.zeros(1, D),
                            np.zeros(1, np.int64), None, None, None, None, False, None, -3.0, 3)  # type: ignore[arg-type]
        v, w, _ = ctl._avoid(step.rgb, step.odom, v, w, xy[far], xy[k:far + 1])
        ctl._t += 1
        if v == 0.0 and w * last_turn < 0.0:
            reversals += 1
        last_turn = w if v == 0.0 else 0.0
        (path,), (turn,) = unicycle(np.array([[v, w]]), 0.2, 1)
        pose = compose(pose, np.array([*path[-1], turn]))
        rim = np.linspace(0.0, 2 * math.pi, 16)
        if inside(pose[:2] + 0.3 * np.stack([np.cos(rim), np.sin(rim)], -1)).any():
            return "collision", t, reversals
        if math.dist(pose[:2], route[-1]) < 0.5:
            return "goal", t, reversals
    return "timeout", steps, reversals


@pytest.mark.parametrize("car", [(3.0, 0.3, 1.8, 4.2), (3.0, -0.8, 1.8, 4.2), (3.0, 0.0, 0.3, 2.0)])
def test_the_field_planner_goes_round_a_car_across_the_route_where_the_arcs_turn_back_and_forth(car):
    """A parked car (or a barrier) across the route, wider than the clear arcs can see past: the
    field's way round leads past it to the route's end without reversing a turn on the spot; the
    arcs alone, checking two seconds ahead, turn back and forth before it."""
    ended, steps, reversals = _drive_past_a_car(car)
    assert ended == "goal" and reversals == 0, (ended, steps, reversals)
    ended, _, reversals = _drive_past_a_car(car, arcs_only=True)
    assert ended != "goal" and reversals > 10, (ended, reversals)


def test_the_navigation_field_leads_round_a_wall_and_keeps_to_the_route():
    wall = np.stack([np.full(31, 2.0), np.linspace(-1.5, 1.5, 31)], -1)  # 3 m across, 2 m ahead
    goal = np.array([4.0, 0.0])
    field = NavigationField(wall, goal, 6.0, 0.2, 0.45, 0.4)
    assert field.at(np.zeros(2)) > 4.0 + 2.0  # the way round is over 2 m longer than the straight line
    first = field.descend(1.0)
    assert first is not None and abs(first[1]) > 0.5  # it leads sideways, round an end of the wall
    assert not np.isfinite(field.at(np.array([2.0, 0.0])))  # the wall itself
    # the route's corridor: with the route bending right, the way round on the right costs less
    # (without a route the field goes round the left end)
    assert first[1] > 0.0
    bend = np.array([[0.0, 0.0], [2.0, -2.5], [4.0, 0.0]])
    routed = NavigationField(wall, goal, 6.0, 0.2, 0.45, 0.4, route=bend, corridor_m=1.0)
    assert routed.descend(1.0)[1] < 0.0
    # a side taken: the other side costs more, so a field that would go either way keeps to it
    for side in (1.0, -1.0):
        kept = NavigationField(wall, goal, 6.0, 0.2, 0.45, 0.4, side=side)
        assert np.sign(kept.descend(1.0)[1]) == side


def test_a_remembered_blocked_point_is_forgotten_where_a_frame_shows_familiar_ground():
    cam, rows = Camera(64, 69.0, 0.4, 0.2, 5.0), near_rows(64, None)
    novelty = np.zeros((4, 8))
    novelty[1, 3:5] = 10.0  # the middle columns blocked a little way ahead
    free = familiar_points(novelty, rows, cam, 1.5, 6.0)
    blocked = blocked_points(novelty, rows, cam, 1.5)
    assert len(free) and len(blocked)
    # nothing beyond a blocked patch counts as free: it is hidden behind what is there
    middle = np.abs(free[:, 1]) < np.abs(blocked[:, 1]).max()
    assert (free[middle, 0] < blocked[:, 0].min()).all()
    memory = ObstacleMemory(50)
    memory.update(0, np.array([[1.0, 0.0], [3.0, 2.0]]), (0.0, 0.0, 0.0))
    kept = memory.update(1, np.zeros((0, 2)), (0.0, 0.0, 0.0), free=np.array([[1.05, 0.05]]))
    assert kept.tolist() == [[3.0, 2.0]]  # the point on familiar ground is gone, the other kept


def test_ground_novelty_is_high_where_the_ground_in_view_is_unlike_the_datas():
    # the data drove on grey paving with a little noise; off the paths the frame shows green lawn
    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal(90, 6, (12, 64, 64, 3)), 0, 255).astype(np.uint8)
    ctl = PoseController(PoseControllerConfig(latent_dim=D))
    ctl.obstacles = ObstacleModel(300)
    ctl.obstacles.fit(rgb, near_rows(64, ctl.config.near_rows_from), np.random.default_rng(1))
    paving = np.clip(rng.normal(90, 6, (64, 64, 3)), 0, 255).astype(np.uint8)
    lawn = paving.copy()
    lawn[32:] = np.clip(rng.normal((60, 140, 50), 6, (32, 64, 3)), 0, 255).astype(np.uint8)
    assert ctl.ground_novelty(lawn) > 3.0 * ctl.ground_novelty(paving)
    from scaleframe.diagnostics import ground_novelty

    scores = ground_novelty(ctl, np.stack([paving, lawn]))
    assert scores is not None and scores[1] > scores[0]
    assert ground_novelty(object(), np.stack([paving])) is None  # a controller without a ground model
    # the score is the most familiar patch of the nearest ground: rows 6-7 of a 64 x 64 frame's grid
    assert ground_rows(64) == range(6, 8)
    fresh = ctl.obstacles.novelty(lawn, ground_rows(64))
    assert ctl.ground_novelty(lawn) == pytest.approx(float(fresh.min()))
    half = lawn.copy()
    half[48:, :32] = paving[48:, :32]  # paving again under the left half of the nearest ground
    assert ctl.ground_novelty(half) < 0.5 * ctl.ground_novelty(lawn)
    # kept for the step's frame (the obstacle check reads it next), not across a refitted model
    ctl.obstacles.fit(np.stack([lawn] * 4), near_rows(64, ctl.config.near_rows_from), np.random.default_rng(1))
    assert ctl.ground_novelty(lawn) < float(fresh.min())


def test_retired_pose_controller_settings_load_at_their_old_default_and_are_refused_otherwise():
    """A config or bundle written before the estimate modes, the arcs planner switch, the driven
    ground and the driving settings now fixed (the fusion weight, the turn threshold, the
    lookahead, arriving, the novelty threshold, the clearance check's seconds, the way round's
    goal, the obstacle memory and its forgetting) were retired holds them at their defaults: it
    loads; another value is refused in one line naming what replaced it."""
    pm = get_plugin_manager()
    old = {"estimate": "direct", "track_gain": 0.3, "facing_rad": 0.6, "particle_count": 1024,
           "avoid_planner": "field", "obstacle_ground": "seen", "ground_ahead_m": 5.0, "fuse": 0.5,
           "turn_in_place_rad": 1.2, "lookahead_m": 1.5, "arrive_m": 0.0, "novel": 1.5, "check_s": 2.0,
           "avoid_goal_m": 4.0, "memory_frames": 50, "forget_free": True}
    cfg = PoseControllerConfig.model_validate({"latent_dim": D, **old})
    assert cfg.latent_dim == D and not set(old) & set(cfg.model_dump())
    loaded = load_config(pm, selections={"method": "scale"},
                         overrides=[f"controller.{k}={str(v).lower()}" for k, v in old.items()])
    assert "estimate" not in loaded["controller"].config.model_dump()
    for key, value, replaced in (("estimate", "track", "estimates each node directly"),
                                 ("avoid_planner", "arcs", "field planner"),
                                 ("obstacle_ground", "driven", "every patch of the near rows"),
                                 ("fuse", 0.3, "the weight FUSE"),
                                 ("lookahead_m", 2, "LOOKAHEAD_M (1.5 m)"),
                                 ("arrive_m", 1, "only V says the robot arrived"),
                                 ("novel", 1.8, "NOVEL (1.5)"),
                                 ("check_s", 1.5, "CHECK_S (2 s)"),
                                 ("avoid_goal_m", 2.5, "AVOID_GOAL_M (4 m)"),
                                 ("memory_frames", 100, "MEMORY_FRAMES (50)"),
                                 ("forget_free", "false", "always forgotten where a frame shows familiar ground")):
        with pytest.raises(ConfigError) as err:
            load_config(pm, selections={"method": "scale"}, overrides=[f"controller.{key}={value}"])
        message = str(err.value)
        assert "\n" not in message and f"controller.{key} is no longer a setting" in message and replaced in message
    # the shipped bundle's header stores every retired field at its old default, and its controller loads
    shipped = Path(__file__).parents[1] / "scaleframe" / "assets" / "garden-bundle" / "config.toml"
    section = {k: v for k, v in tomllib.loads(shipped.read_text())["controller"].items() if k != "name"}
    assert set(PoseControllerConfig.retired_fields) <= set(section)
    assert PoseControllerConfig.model_validate(section).latent_dim == section["latent_dim"]


def test_recoverys_command_passes_the_obstacle_check_the_routes_commands_pass():
    """A command toward what the frame shows blocked (the right half, about 1.1 m ahead) comes back
    as one whose next seconds pass clear of it; with nothing blocked it comes back as it was."""
    novelty = np.zeros((4, 8))
    novelty[1, 4:] = 10.0
    ctl = PoseController(PoseControllerConfig(latent_dim=D))
    ctl.reset()
    ctl.obstacles.novelty = lambda rgb, rows: novelty  # type: ignore[method-assign]
    rgb = np.zeros((64, 64, 3), np.uint8)
    toward = np.array([1.0, -1.0], np.float32)  # ahead and to the right, into the blocked points
    v, w = ctl.cleared(rgb, (0.0, 0.0, 0.0), toward)
    assert (v, w) != tuple(toward)
    blocked = ctl._blocked.update(ctl._t, np.empty((0, 2)), (0.0, 0.0, 0.0))
    path = unicycle(np.array([[v, w]]), CHECK_S, 10)[0][0]
    assert np.hypot(*(path[:, None, :] - blocked[None]).transpose(2, 0, 1)).min() >= ctl.config.clearance_m
    free = PoseController(PoseControllerConfig(latent_dim=D))
    free.reset()
    free.obstacles.novelty = lambda rgb, rows: np.zeros((4, 8))  # type: ignore[method-assign]
    np.testing.assert_array_equal(free.cleared(rgb, (0.0, 0.0, 0.0), toward), toward)
