"""The novelty AUROC diagnostic: per-set and pooled figures, and world-rendered unseen sets."""

import numpy as np
import pytest

from scaleframe.data import DatasetWriter, OfflineDataset, Trajectory
from scaleframe.diagnostics import auroc, novelty_diagnostics, render_unseen_sets


def test_auroc_is_one_when_every_positive_scores_above_every_negative_and_half_on_ties():
    assert auroc(np.array([0.0, 1.0]), np.array([2.0, 3.0])) == 1.0
    assert auroc(np.array([1.0, 1.0]), np.array([1.0])) == 0.5


def test_novelty_diagnostics_reports_each_unseen_set_and_the_pool():
    # "frames" are single numbers here: encode is the identity and the score is the value itself
    seen = np.array([0.0, 1.0, 2.0])
    unseen = {"dusk": np.array([5.0, 6.0]), "obstacles": np.array([0.5, 1.5])}
    out = novelty_diagnostics(lambda z: z, seen, unseen, encode=lambda x: x)
    assert out["novelty_auroc_dusk"] == 1.0
    assert out["novelty_auroc_obstacles"] == pytest.approx(0.5)
    assert out["novelty_auroc"] == pytest.approx((6 + 3) / 12)


@pytest.mark.slow
def test_the_world_renders_the_three_unseen_sets_at_the_data_size(tmp_path):
    size, n = 32, 6
    path = tmp_path / "garden"
    attrs = {"scenario": "garden", "world_seed": 0, "scale": 0.2, "rate_hz": 5.0, "image_size": [size, size],
             "camera_fov_deg": 69.0, "v_max": 3.0, "w_max": 2.52}
    with DatasetWriter(path, attrs) as writer:
        pose = np.zeros((n, 3))
        writer.write(Trajectory(index=0, rgb=np.zeros((n, size, size, 3), np.uint8), odom=np.zeros((n, 3)),
                                action=np.zeros((n, 2)), collision=np.zeros(n, bool), time=np.arange(n) / 5.0,
                                gt_pose=pose, lighting="morning", seed=0))
    sets = render_unseen_sets(OfflineDataset.open(path, image_size=size), count=3, seed=0, min_distance=1.0)
    assert set(sets) == {"dusk", "obstacles", "unvisited"}
    for frames in sets.values():
        assert frames.dtype == np.uint8 and frames.shape[1:] == (size, size, 3) and len(frames) >= 1
    assert sets["dusk"].mean() < 0.8 * sets["unvisited"].mean()  # dusk is darker than a seen lighting
