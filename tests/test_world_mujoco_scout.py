"""The MuJoCo Scout-mini world: gymnasium contract, driving, conditions, routes, pictures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import gymnasium
import numpy as np
import pytest
import scaleframe_worlds.mujoco_scout  # noqa: F401  (registers the gymnasium ids)
from gymnasium.utils.env_checker import check_env
from scaleframe_worlds.mujoco_scout import ENV_IDS
from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv
from scaleframe_worlds.mujoco_scout.layout import make_layout
from scaleframe_worlds.mujoco_scout.routes import (
    OccupancyGrid,
    RoutePlanner,
    difficulty_band,
    sample_pose,
    sample_route,
)
from scaleframe_worlds.mujoco_scout.topdown import GOAL, START, TopDownFigure, TopDownMap

from scaleframe.cli import main
from scaleframe.errors import ConfigError
from scaleframe.evaluation.trials import TrialSpec

# flat, empty ground for driving figures: the plaza's paved square, nothing moving
FLAT = {"scale": 0.2, "pedestrians": 0, "shuttle": False, "odom_noise": 0.0}


@pytest.fixture(scope="module")
def plaza() -> ScoutMiniEnv:
    env = ScoutMiniEnv("plaza", **FLAT)
    yield env
    env.close()


@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
def test_each_registered_id_passes_check_env(env_id: str) -> None:
    env = gymnasium.make(env_id, scale=0.1)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_same_seed_gives_byte_identical_first_frames() -> None:
    env = ScoutMiniEnv("office_park", scale=0.2)
    first, info = env.reset(seed=7)
    env.step(np.array([1.0, 0.5], np.float32))
    again, info_again = env.reset(seed=7)
    assert first["rgb"].tobytes() == again["rgb"].tobytes()
    np.testing.assert_array_equal(info["pose"], info_again["pose"])
    other, _ = env.reset(seed=8)
    assert other["rgb"].tobytes() != first["rgb"].tobytes()
    env.close()


def _drive(env: ScoutMiniEnv, v: float, w: float, settle: int = 8, measure: int = 5
           ) -> tuple[float, float]:
    """Achieved (v, w) at steady state, from ground-truth poses over ``measure`` steps."""
    env.reset(seed=0, options={"start": (-4.5, -2.0, 0.0)})
    action = np.array([v, w], np.float32)
    for _ in range(settle):
        env.step(action)
    poses = [env.pose()]
    for _ in range(measure):
        _, _, _, _, info = env.step(action)
        assert not info["collision"]
        poses.append(env.pose())
    arc, turn = 0.0, 0.0
    for (x0, y0, a0), (x1, y1, a1) in zip(poses, poses[1:], strict=False):
        d_yaw = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
        chord = math.hypot(x1 - x0, y1 - y0)
        # an arc of angle d_yaw is longer than its chord by (d/2) / sin(d/2)
        arc += chord * (d_yaw / 2 / math.sin(d_yaw / 2) if abs(d_yaw) > 1e-9 else 1.0)
        turn += d_yaw
    t = measure * env.control_dt
    return arc / t * np.sign(v or 1.0), turn / t


@pytest.mark.parametrize("v, w", [
    (0.5, 0.0), (1.0, 0.0), (1.5, 0.0),  # straight
    (0.0, 0.5), (0.0, 1.0), (0.0, 1.5), (0.0, -1.5),  # turning in place
    (0.5, 0.5), (1.0, 1.0), (1.5, 1.5), (1.0, -0.5), (-0.5, 1.0),  # combined
])
def test_robot_tracks_its_command_at_steady_state(plaza: ScoutMiniEnv, v: float, w: float
                                                  ) -> None:
    got_v, got_w = _drive(plaza, v, w)
    if v:
        assert abs(got_v - v) <= 0.05 * abs(v), (got_v, v)
    else:
        assert abs(got_v) < 0.01
    if w:
        assert abs(got_w - w) <= 0.10 * abs(w), (got_w, w)
    else:
        assert abs(got_w) < 0.01


def test_odometry_follows_truth_without_slip_and_drifts_with_it(plaza: ScoutMiniEnv) -> None:
    def drift(slip: float) -> float:
        obs, info = plaza.reset(seed=3, options={"start": (-4.5, -2.0, 0.0), "slip": slip})
        x0, y0, a0 = info["pose"]
        for _ in range(10):
            obs, _, _, _, info = plaza.step(np.array([1.0, 0.4], np.float32))
        dx, dy = info["pose"][0] - x0, info["pose"][1] - y0
        c, s = math.cos(-a0), math.sin(-a0)
        truth = np.array([c * dx - s * dy, s * dx + c * dy])
        return float(np.linalg.norm(obs["odom"][:2] - truth))

    assert drift(0.0) < 0.05
    assert drift(0.5) > 0.5


def test_driving_into_a_building_is_a_collision() -> None:
    seed = next(s for s in range(20) if make_layout("office_park", 0.2, s).buildings)
    env = ScoutMiniEnv("office_park", scale=0.2, world_seed=seed, pedestrians=0, shuttle=False)
    b = env.layout.buildings[0]
    # face the building's west wall from 1 m away (chassis half-length 0.3 m)
    start = (b.x - b.sx / 2 - 1.3, b.y, 0.0)
    env.reset(seed=0, options={"start": start})
    hit = None
    for k in range(10):
        _, reward, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if info["collision"]:
            hit = k
            break
    assert hit is not None and terminated and reward == -10.0
    assert info["collided_with"] == "scenery"
    assert abs(info["pose"][0] - (b.x - b.sx / 2 - 0.305)) < 0.1  # stopped at the wall
    env.close()


def test_standing_on_the_bus_loop_the_bus_hits_the_robot_and_the_step_says_so() -> None:
    env = ScoutMiniEnv("office_park", scale=0.2, pedestrians=0, shuttle=True)
    try:
        env.reset(seed=0)
        x, y, yaw = env.movers([1.5])[0, 0, :3]  # where the bus will be in 1.5 s, on its loop
        env.reset(seed=0, options={"start": (float(x), float(y), float(yaw) + np.pi / 2)})
        info = {"collision": False}
        for _ in range(40):  # 4 m/s: it arrives within 2 s
            _, _, terminated, _, info = env.step(np.zeros(2, np.float32))
            if info["collision"]:
                break
        assert info["collision"] and terminated and info["collided_with"] == "bus"
    finally:
        env.close()


def test_lighting_changes_at_reset_without_a_recompile(plaza: ScoutMiniEnv) -> None:
    model = plaza.model
    dusk, _ = plaza.reset(seed=1, options={"lighting": "dusk"})
    afternoon, _ = plaza.reset(seed=1, options={"lighting": "afternoon"})
    assert plaza.model is model
    assert dusk["rgb"].tobytes() != afternoon["rgb"].tobytes()
    assert dusk["rgb"].mean() < afternoon["rgb"].mean()  # dusk is darker


def test_render_at_leaves_the_episode_untouched() -> None:
    a = ScoutMiniEnv("garden", scale=0.2)
    b = ScoutMiniEnv("garden", scale=0.2)
    a.reset(seed=4)
    b.reset(seed=4)
    action = np.array([0.8, 0.3], np.float32)
    a.step(action)
    b.step(action)
    qpos = a.data.qpos.copy()
    image = a.render_at((0.0, 0.0, 1.0))
    assert image.shape == (64, 64, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(a.data.qpos, qpos)
    obs_a, *_ = a.step(action)
    obs_b, *_ = b.step(action)
    assert obs_a["rgb"].tobytes() == obs_b["rgb"].tobytes()
    np.testing.assert_array_equal(obs_a["odom"], obs_b["odom"])


def test_geodesic_route_is_no_shorter_than_the_straight_line() -> None:
    layout = make_layout("garden", 0.2, 0)
    planner = RoutePlanner(OccupancyGrid.from_layout(layout))
    rng = np.random.default_rng(0)
    for _ in range(5):
        start = sample_pose(rng, planner.grid)
        goal = sample_pose(rng, planner.grid)
        route = planner.route(start, goal)
        assert route is not None
        assert route.length >= math.dist(start[:2], goal[:2]) - 1e-9
        np.testing.assert_allclose(route.waypoints[0], start[:2])
        np.testing.assert_allclose(route.waypoints[-1], goal[:2])


@pytest.mark.parametrize("difficulty", ["easy", "medium", "hard"])
def test_route_sampler_respects_the_difficulty_band(difficulty: str) -> None:
    layout = make_layout("garden", 0.2, 0)
    planner = RoutePlanner(OccupancyGrid.from_layout(layout))
    lo, hi = difficulty_band(difficulty, 0.2)
    assert (lo, hi) == {"easy": (2, 10), "medium": (10, 30), "hard": (30, 40)}[difficulty]
    rng = np.random.default_rng(1)
    for _ in range(3):
        route = sample_route(rng, planner, difficulty, scale=0.2)
        assert lo <= route.length <= hi


def test_reset_places_novel_obstacles_on_the_route_and_starts_off_paths() -> None:
    env = ScoutMiniEnv("plaza", scale=0.2)
    _, info = env.reset(seed=2, options={"difficulty": "medium", "obstacles": 2})
    assert len(env.obstacles) == 2 and info["geodesic_to_goal"] > 0
    assert {k for k, _ in env.obstacles} <= {"car", "barrier", "bin"}
    _, info = env.reset(seed=2, options={"start_off_path": True})
    assert not env.grid.on_path(info["pose"]) and "geodesic_to_goal" not in info
    assert len(env.obstacles) == 0


def test_world_show_writes_a_png(tmp_path) -> None:
    out = tmp_path / "garden.png"
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2"]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] > image.shape[0] > 0  # the park is long


def _spec(path: Path, *trials: tuple[str, tuple, tuple]) -> str:
    """A trial spec file as `scaleframe eval` writes it, of (trial id, start, goal)."""
    specs = []
    for trial_id, start, goal in trials:
        scenario, difficulty, index = trial_id.split("/")
        specs.append(TrialSpec(trial_id, scenario, difficulty, int(index), 0, "nominal", start, goal, 10.0,
                               None, 0.1, 0, 100).to_dict())
    path.write_text(json.dumps(specs))
    return str(path)


def test_world_show_draws_metre_ticks_and_each_trials_start_and_goal_at_its_coordinates(tmp_path) -> None:
    # garden at scale 0.2 is 54 x 10 m; at 20 px/m world (x, y) is 20 px per metre from the map's
    # top-left corner (-27, 5), which the figure puts at `origin`
    spec = _spec(tmp_path / "trials_spec.json",
                 ("garden/easy/00", (-20.0, 2.0, 0.0), (15.0, -3.0, 0.0)),
                 ("garden/medium/01", (5.0, 4.0, math.pi / 2), (-10.0, -4.0, 0.0)),
                 ("plaza/easy/00", (0.0, 0.0, 0.0), (10.0, 1.0, 0.0)))  # another scenario: not drawn
    out = tmp_path / "garden.png"
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2", "--px-per-m", "20",
                 "--trials", spec]) == 0
    image = cv2.imread(str(out)).astype(int)
    ox, oy = TopDownFigure(TopDownMap(make_layout("garden", 0.2, 0), 20.0)).origin

    def at(x: float, y: float) -> np.ndarray:
        return image[round(oy + (5 - y) * 20), round(ox + (x + 27) * 20)]

    for x, y in ((-20, 2), (5, 4)):
        assert np.abs(at(x, y) - START).max() < 30, f"no start marker at ({x}, {y})"
    for x, y in ((15, -3), (-10, -4)):
        assert np.abs(at(x, y) - GOAL).max() < 30, f"no goal marker at ({x}, {y})"
    for x, y in ((0, 0), (10, 1)):  # the plaza trial's places
        assert np.abs(at(x, y) - START).max() > 60 and np.abs(at(x, y) - GOAL).max() > 60
    # ticks every 5 m below the map's bottom edge (y = -5), none between them
    below = oy + 10 * 20 + 3
    for x in (-25, -5, 0, 5, 25):
        assert image[below, round(ox + (x + 27) * 20)].max() < 80, f"no tick at x = {x} m"
    for x in (-22.5, 2.5, 12.5):
        assert image[below, round(ox + (x + 27) * 20)].min() > 200, f"a tick at x = {x} m"


@pytest.mark.parametrize("content, says", [
    ("{not json", "not a trial spec"),
    ('[{"trial_id": "garden/easy/00"}]', "entry 0 is not a trial"),
    (None, "no such file"),
    ("plaza", "no trial of 'garden' (the spec holds trials of: plaza)"),
    ("garden at scale 1", "lies outside garden at world.scale 0.2"),
])
def test_world_show_refuses_a_bad_trial_spec_in_one_line(tmp_path, capsys, content, says) -> None:
    path = tmp_path / "spec.json"
    if content == "plaza":
        _spec(path, ("plaza/easy/00", (0.0, 0.0, 0.0), (10.0, 1.0, 0.0)))
    elif content == "garden at scale 1":
        _spec(path, ("garden/easy/00", (84.9, 10.9, 0.0), (104.1, -0.9, 0.0)))
    elif content is not None:
        path.write_text(content)
    out = tmp_path / "garden.png"
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2",
                 "--trials", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and "\n" not in err
    assert not out.exists()


@pytest.mark.parametrize("settings, field", [
    ({"lighting": "sunset"}, "lighting"),
    ({"scale": -1.0}, "scale"),
    ({"image_size": 3}, "image_size"),
])
def test_bad_settings_are_one_line_config_errors(settings: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        ScoutMiniEnv("garden", **settings)
    assert field in str(err.value) and "\n" not in str(err.value)


def test_a_bad_action_is_a_value_error_and_a_bad_reset_option_a_config_error(plaza: ScoutMiniEnv) -> None:
    plaza.reset(seed=0)
    with pytest.raises(ValueError, match="finite") as err:  # a caller's bug, not a user's setting
        plaza.step(np.array([np.nan, 0.0], np.float32))
    assert "\n" not in str(err.value) and not isinstance(err.value, ConfigError)
    with pytest.raises(ConfigError, match="lighting"):
        plaza.reset(options={"lighting": "sunset"})
    with pytest.raises(ConfigError, match="unknown reset option"):
        plaza.reset(options={"lightning": "dusk"})


def test_cli_reports_a_bad_lighting_in_one_line(capsys) -> None:
    assert main(["config", "show", "--world", "garden", "--set", "world.lighting=sunset"]) == 2
    err = capsys.readouterr().err.strip()
    assert "world.lighting" in err and "\n" not in err


def test_a_reset_sets_the_episode_time_limit_that_truncates(plaza: ScoutMiniEnv) -> None:
    plaza.reset(seed=0, options={"max_steps": 2})
    assert [plaza.step(np.zeros(2, np.float32))[3] for _ in range(2)] == [False, True]
    plaza.reset(seed=0)  # back to world.max_steps
    assert not plaza.step(np.zeros(2, np.float32))[3] and plaza.config.max_steps > 2
    with pytest.raises(ConfigError, match="max_steps"):
        plaza.reset(options={"max_steps": 0})


def test_world_show_legend_shows_every_colour_the_wayfinding_markers_have(tmp_path) -> None:
    from scaleframe_worlds.mujoco_scout.layout import MARKER_COLOURS

    out = tmp_path / "garden.png"
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2"]) == 0
    legend = cv2.imread(str(out))[-60:].reshape(-1, 3).astype(int)  # below the map: the axis and the legend
    for rgb in MARKER_COLOURS:
        bgr = np.array([round(255 * c) for c in rgb[::-1]])
        assert (np.abs(legend - bgr).max(axis=1) <= 2).sum() >= 20, f"no legend swatch of colour {rgb}"
