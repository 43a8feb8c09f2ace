"""The behaviour policy's tour: every segment of the paths once each way, driven on and on by each
recording of a collection so that a collection covers the paths both ways in each lighting."""

from __future__ import annotations

import numpy as np
import pytest

from scaleframe.data.collect import CollectConfig, drive_recording, plan_recordings
from scaleframe.data.coverage import path_coverage


def _drives_along(points: np.ndarray, samples: np.ndarray, radius: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """Per path sample: whether a step of the closed polyline ``points`` passes within ``radius``
    heading along it, and against it."""
    step = np.roll(points, -1, axis=0) - points
    heading = step / np.maximum(np.hypot(*step.T), 1e-9)[:, None]
    near = np.hypot(*(points[None, :, :] - samples[:, None, :2]).transpose(2, 0, 1)) <= radius
    cos = samples[:, 2:] @ heading.T
    return (near & (cos >= 0.9)).any(1), (near & (cos <= -0.9)).any(1)


@pytest.mark.parametrize(("scenario", "scale"), [("garden", 0.2), ("office_park", 0.2), ("plaza", 0.2),
                                                 ("garden", 1.0)])
def test_the_tour_drives_every_stretch_of_path_both_ways(scenario: str, scale: float) -> None:
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.layout import make_layout
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory
    from scaleframe_worlds.mujoco_scout.routes import OccupancyGrid, RoutePlanner, path_network, path_tour

    layout = make_layout(scenario, scale, 0)
    grid = OccupancyGrid.from_layout(layout)
    network = path_network(layout)
    tour = path_tour(network, RoutePlanner(grid), np.random.default_rng(0))
    samples = ScoutWorldFactory(scenario).path_samples(ScoutWorldConfig(scale=scale), 1.0)
    forward, backward = _drives_along(tour.points, samples)
    assert forward.all() and backward.all(), (np.flatnonzero(~forward), np.flatnonzero(~backward))
    # once each way and no more: the tour is twice the network (plus short connectors)
    network_m = sum(float(np.hypot(*np.diff(p, axis=0).T).sum()) for _, _, p in network.edges)
    assert 2 * network_m - 1e-6 <= tour.length <= 2 * network_m + 1.0
    assert all(grid.is_free(p) for p in tour.points)  # drivable all the way
    # it turns around on the spot at dead ends and at some junctions, and turns at junctions
    degree = np.bincount([u for u, _, _ in network.edges] + [v for _, v, _ in network.edges],
                         minlength=len(network.nodes))
    n = len(tour.points)
    around = {"dead end": 0, "junction": 0}
    for k in np.flatnonzero(tour.stop):
        a, b = tour.points[k] - tour.points[k - 1], tour.points[(k + 1) % n] - tour.points[k]
        near = np.hypot(*(network.nodes - tour.points[k]).T)
        if a @ b < -0.9 * np.hypot(*a) * np.hypot(*b) and near.min() < 1.0:
            around["junction" if degree[int(np.argmin(near))] >= 3 else "dead end"] += 1
    assert around["dead end"] == int((degree == 1).sum()), around  # every dead end, once
    if scale == 1.0:
        assert around["junction"] >= 1, around


def test_a_recording_drives_on_along_the_tour_from_its_start_at_its_pace_or_faster() -> None:
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    env = ScoutMiniEnv("garden", scale=0.2, image_size=16, pedestrians=0)
    tour = env.path_tour()
    policy = env.behaviour_policy(np.random.default_rng(0))
    obs, info = env.reset(seed=0, options={"start": policy.start_pose()})
    assert np.hypot(*(np.array(policy.start_pose()[:2]) - tour.points[0])) < 0.5  # at the tour's start
    driven = []
    for _ in range(600):  # two minutes, one drive
        obs, _, _, _, info = env.step(policy.act(obs, info))
        assert not info["collision"]
        driven.append(policy.along[policy.progress])
    env.close()
    n = min(len(policy.waypoints), len(tour.points))
    np.testing.assert_allclose(policy.waypoints[:n], tour.points[:n])  # its route is the tour, in order
    assert np.all(np.diff(driven) >= 0)  # it never goes back along it
    assert driven[-1] >= 0.9 * env.config.behaviour.tour_speed * 120.0


@pytest.mark.slow
def test_a_short_collection_covers_the_small_garden_both_ways_in_each_lighting() -> None:
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory

    # the small garden's tour is 139 m; at the pace tour_speed (0.45 m/s) a recording drives it in
    # about 310 s, and 12 minutes give each of the two lightings 360 s
    env = ScoutMiniEnv("garden", scale=0.2, image_size=16, pedestrians=0)
    config = CollectConfig(minutes=12, trajectory_seconds=(20.0, 40.0), collision_share=0.1)
    trajs = [t for plan in plan_recordings(config, 0, env.data_lighting) for t in drive_recording(env, plan, config, 0)]
    env.close()
    assert any(t.collision[-1] for t in trajs)
    poses = np.concatenate([t.gt_pose for t in trajs])
    lighting = np.repeat([t.lighting for t in trajs], [len(t.gt_pose) for t in trajs])
    samples = ScoutWorldFactory("garden").path_samples(ScoutWorldConfig(scale=0.2), 1.0)
    coverage = path_coverage(samples, poses, lighting)
    assert set(coverage) == {"morning", "afternoon"}
    for lighting_name, cov in coverage.items():
        assert cov["forward"] >= 0.95 and cov["backward"] >= 0.95, (lighting_name, coverage)


def test_the_retired_tour_overlap_loads_at_its_old_default_and_is_refused_otherwise() -> None:
    from scaleframe.config import load_config
    from scaleframe.errors import ConfigError
    from scaleframe.plugins import load_plugins

    pm = load_plugins()
    config = load_config(pm, overrides=["world.behaviour.tour_overlap_m=12.0"])  # what bundles hold
    assert "tour_overlap_m" not in config.to_toml()
    with pytest.raises(ConfigError, match="tour_overlap_m is no longer a setting: a collection's trajectories "
                                          "are chunks of one continuous drive"):
        load_config(pm, overrides=["world.behaviour.tour_overlap_m=5"])
