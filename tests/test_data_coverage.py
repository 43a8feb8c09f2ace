"""Coverage of the world's paths by a dataset: each way, per lighting, as a share of length."""

from __future__ import annotations

import numpy as np

from scaleframe.data.coverage import path_coverage


def _straight_path(length: int = 10) -> np.ndarray:
    """Points every metre along y = 0 from x = 0.5 to 9.5, direction +x."""
    x = np.arange(length) + 0.5
    return np.column_stack([x, np.zeros(length), np.ones(length), np.zeros(length)])


def test_a_path_driven_one_way_is_covered_forward_only():
    samples = _straight_path()
    poses = np.column_stack([np.linspace(0, 10, 50), np.zeros(50), np.zeros(50)])  # heading +x
    out = path_coverage(samples, poses, ["morning"] * 50)
    assert out == {"morning": {"forward": 1.0, "backward": 0.0, "both_ways": 0.0}}


def test_each_way_and_each_lighting_are_counted_apart():
    samples = _straight_path()
    there = np.column_stack([np.linspace(0, 10, 50), np.zeros(50), np.zeros(50)])
    # back from x = 10 to 5, 0.5 m beside it: reaches the points x >= 4.5 (within 1.5 m), 6 of 10
    back = np.column_stack([np.linspace(10, 5, 25), np.full(25, 0.5), np.full(25, np.pi)])
    poses = np.vstack([there, back])
    out = path_coverage(samples, poses, ["morning"] * 50 + ["afternoon"] * 25)
    assert out["morning"] == {"forward": 1.0, "backward": 0.0, "both_ways": 0.0}
    assert out["afternoon"] == {"forward": 0.0, "backward": 0.6, "both_ways": 0.0}
    both = path_coverage(samples, poses, ["morning"] * 75)["morning"]
    assert both == {"forward": 1.0, "backward": 0.6, "both_ways": 0.6}


def test_frames_too_far_or_across_the_path_do_not_count():
    samples = _straight_path()
    far = np.column_stack([np.linspace(0, 10, 50), np.full(50, 2.0), np.zeros(50)])  # 2 m beside it
    across = np.column_stack([np.linspace(0, 10, 50), np.zeros(50), np.full(50, np.pi / 2)])  # heading +y
    out = path_coverage(samples, np.vstack([far, across]), ["noon"] * 100)
    assert out["noon"] == {"forward": 0.0, "backward": 0.0, "both_ways": 0.0}


def test_the_simulated_world_gives_its_paths_as_evenly_spaced_unit_directions():
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory

    samples = ScoutWorldFactory("garden").path_samples(ScoutWorldConfig(scale=0.2), 1.0)
    assert samples.shape[1] == 4 and len(samples) > 20
    np.testing.assert_allclose(np.hypot(samples[:, 2], samples[:, 3]), 1.0)
    assert np.abs(samples[:, 0]).max() <= 270 * 0.2 / 2  # the garden is 270 x 50 m at scale 1
