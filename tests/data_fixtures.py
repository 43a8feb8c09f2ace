"""Small synthetic datasets for data tests."""

from __future__ import annotations

import numpy as np

from scaleframe.data import Trajectory

ATTRS = {"scenario": "garden", "world_seed": 0, "rate_hz": 5.0, "image_size": [8, 8],
         "camera_fov_deg": 69.0, "v_max": 3.0, "w_max": 2.52}


def make_trajectory(index: int, length: int, size: int = 8, lighting: str = "morning",
                    collide_at_end: bool = False) -> Trajectory:
    rng = np.random.default_rng(index)
    t = np.arange(length)
    rgb = np.broadcast_to((t[:, None, None, None] * 5 + index * 40) % 256, (length, size, size, 3))
    collision = np.zeros(length, bool)
    if collide_at_end:
        collision[-1] = True
    return Trajectory(
        index=index, rgb=rgb.astype(np.uint8), odom=np.c_[t * 0.2, np.zeros(length), np.zeros(length)],
        action=rng.uniform(-1, 1, (length, 2)), collision=collision, time=t / 5.0,
        gt_pose=np.c_[t * 0.2, np.zeros(length), np.zeros(length)], lighting=lighting, seed=index)
