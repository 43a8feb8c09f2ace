"""How much of a world's path network a dataset drove, each way, under each recording lighting.

SCALE's map can only route along what the data drove: a path driven one way only gives edges one
way, and a turn never made at a junction is a route never found. The figure is measured from the
dataset's ground-truth poses (for diagnostics only; nothing learned reads it) against points every
metre along the world's paths: a point counts as driven *forward* under a lighting when a frame of
that lighting lies within ``radius_m`` of it heading within ``heading_tol_rad`` of the path's
direction there, *backward* when heading within that of the opposite direction. Because the
points are evenly spaced, a share of points is a share of path length.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def path_coverage(samples: np.ndarray, poses: np.ndarray, lighting: list[str] | np.ndarray,
                  radius_m: float = 1.5, heading_tol_rad: float = np.pi / 4) -> dict[str, dict[str, float]]:
    """Per lighting: the share of path length driven ``forward``, ``backward`` and ``both_ways``.

    samples:  ``float [N, 4]`` (x, y, dx, dy): points along the paths and their unit direction.
    poses:    ``float [M, 3]`` ground-truth (x, y, yaw) of every frame.
    lighting: ``[M]`` the recording lighting of each frame.
    """
    from scipy.spatial import cKDTree

    samples, poses, lighting = np.asarray(samples, float), np.asarray(poses, float), np.asarray(lighting)
    out: dict[str, dict[str, float]] = {}
    cos_tol = float(np.cos(heading_tol_rad))
    for name in sorted(set(lighting.tolist())):
        frames = poses[lighting == name]
        heading = np.column_stack([np.cos(frames[:, 2]), np.sin(frames[:, 2])])
        near = cKDTree(frames[:, :2]).query_ball_point(samples[:, :2], radius_m) if len(samples) else []
        forward = np.zeros(len(samples), bool)
        backward = np.zeros(len(samples), bool)
        for i, idx in enumerate(near):
            if idx:
                cos = heading[idx] @ samples[i, 2:]
                forward[i], backward[i] = bool((cos >= cos_tol).any()), bool((cos <= -cos_tol).any())
        n = max(len(samples), 1)
        out[name] = {"forward": float(forward.sum() / n), "backward": float(backward.sum() / n),
                     "both_ways": float((forward & backward).sum() / n)}
    return out


def dataset_coverage(dataset: Any, pm: Any, spacing_m: float = 1.0) -> dict[str, Any] | None:
    """:func:`path_coverage` of an opened dataset in the world it was collected in, or None when that
    world cannot say where its paths are (the real robot; a scenario no plugin provides)."""
    from scaleframe.components import PathSamplingWorldFactory
    from scaleframe.errors import ConfigError
    from scaleframe.evaluation.world import dataset_world_config

    try:
        _, info, config = dataset_world_config(dataset.attrs, pm)
    except ConfigError:
        return None
    factory = info.component.factory
    if not isinstance(factory, PathSamplingWorldFactory):
        return None
    samples = factory.path_samples(config, spacing_m)
    poses = dataset.load_gt_pose()
    lighting = np.repeat([t.lighting for t in dataset.trajectories], [t.length for t in dataset.trajectories])
    per = path_coverage(samples, poses, lighting)
    return {"path_length_m": float(len(samples) * spacing_m), "per_lighting": per,
            "both_ways_min": min((v["both_ways"] for v in per.values()), default=0.0)}
