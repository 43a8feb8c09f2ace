"""Frames of conditions a dataset never showed, for judging a novelty estimator (``diagnose``).

Three sets, each rendered in the dataset's own layout:

- ``lighting`` (``dusk`` by default): the poses of ``count`` dataset frames under a preset the
  data never had (seen places, unseen light);
- ``obstacles``: a seen lighting, the camera 2.5-5 m before a novel obstacle placed on a path and
  facing it;
- ``unvisited``: off-path poses at least ``min_distance`` m from every pose of the data, under a
  seen lighting.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from scaleframe_worlds.mujoco_scout.routes import OccupancyGrid, sample_pose


class RenderingWorld(Protocol):
    """What the frames are made with (the simulated Scout's ``ScoutMiniEnv``)."""

    grid: OccupancyGrid
    obstacles: list[tuple[str, tuple[float, float, float]]]  # (name, pose) of the placed obstacles

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        ...

    def render_at(self, pose: Sequence[float]) -> np.ndarray:
        ...


def unseen_condition_frames(env: RenderingWorld, data_poses: np.ndarray, seen_lighting: list[str], count: int,
                            seed: int, lighting: str, min_distance: float) -> dict[str, np.ndarray]:
    """``{lighting, "obstacles", "unvisited"}`` -> ``uint8 [N, S, S, 3]`` (see the module doc);
    ``data_poses [M, 3]``: the dataset's ground-truth poses; ``seen_lighting``: its presets."""
    rng = np.random.default_rng([seed, 3])
    poses = np.asarray(data_poses)
    out: dict[str, np.ndarray] = {}
    env.reset(seed=seed, options={"lighting": lighting})
    pick = rng.choice(len(poses), size=min(count, len(poses)), replace=False)
    out[lighting] = np.stack([env.render_at(poses[i]) for i in pick])

    frames = []
    for i in range(count):
        light = seen_lighting[int(rng.integers(len(seen_lighting)))]
        env.reset(seed=seed * 10007 + i, options={"lighting": light, "obstacles": 1})
        _, (x, y, _) = env.obstacles[0]
        heading, back = rng.uniform(-np.pi, np.pi), rng.uniform(2.5, 5.0)
        frames.append(env.render_at((x - back * np.cos(heading), y - back * np.sin(heading), heading)))
    out["obstacles"] = np.stack(frames)

    frames, tries = [], 0
    env.reset(seed=seed, options={"lighting": seen_lighting[0]})
    while len(frames) < count and tries < 50 * count:
        tries += 1
        pose = sample_pose(rng, env.grid, on_path=False)
        if np.linalg.norm(poses[:, :2] - np.asarray(pose[:2]), axis=1).min() >= min_distance:
            frames.append(env.render_at(pose))
    if frames:
        out["unvisited"] = np.stack(frames)
    return out
