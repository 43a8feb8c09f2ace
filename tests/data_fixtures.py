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


def make_noisy_trajectory(index: int, size: int = 16) -> Trajectory:
    """Frames of noise (gzip cannot shrink them) and a length of 12 to 27, both fixed by the index."""
    rng = np.random.default_rng([7, index])
    length = 12 + (index * 7) % 16
    t = np.arange(length)
    return Trajectory(
        index=index, rgb=rng.integers(0, 256, (length, size, size, 3), dtype=np.uint8),
        odom=rng.normal(size=(length, 3)), action=rng.uniform(-1, 1, (length, 2)),
        collision=(t == length - 1) if index % 3 == 0 else np.zeros(length, bool), time=t / 5.0,
        gt_pose=rng.normal(size=(length, 3)), lighting=("morning", "afternoon")[index % 2], seed=index)


def write_single_file(path, trajectories: list[Trajectory], partial: Trajectory | None = None,
                      attrs: dict | None = None) -> None:
    """A dataset in the old single-file layout (format 1): root attributes and one group per trajectory,
    as scaleframe wrote it before datasets were folders; ``partial`` is left as an interrupted group."""
    import h5py

    root = {**ATTRS, **(attrs or {}), "format_version": 1}
    with h5py.File(path, "w") as f:
        f.attrs.update(root)
        for traj, prefix in [(t, "traj_") for t in trajectories] + ([(partial, "partial_")] if partial else []):
            group = f.create_group(f"{prefix}{traj.index:05d}")
            for name in ("rgb", "odom", "action", "collision", "time", "gt_pose"):
                group.create_dataset(name, data=getattr(traj, name))
            group.attrs.update({**root, **traj.attrs, "lighting": traj.lighting, "seed": traj.seed,
                                "index": traj.index, "length": traj.length})
            if prefix == "traj_":
                group.attrs["complete"] = True


def write_lit_dataset(path, size: int = 8, trajectories: int = 5, length: int = 30):
    """A dataset folder of ``trajectories`` synthetic drives of ``size`` x ``size`` frames,
    morning and afternoon in turn; returns ``path``."""
    from scaleframe.data import DatasetWriter

    with DatasetWriter(path, {**ATTRS, "image_size": [size, size]}) as writer:
        for i in range(trajectories):
            writer.write(make_trajectory(i, length, size=size, lighting=("morning", "afternoon")[i % 2]))
    return path
