"""A hand-checkable stand-in for a trained bundle, and a world it can drive in.

StubModel (a :class:`scaleframe.interfaces.DeployedModel`): latents are 2-D positions read off
the pixels. encode: z = (red, green) / 10 of the frame's mean colour; V(z, g) = -2 ||z - g||
(steps), floored nowhere (d_max 29, V_min -30); pi(z, g) = g - z clipped; novelty = squared
distance to the origin; psi: z_k = z_{k-1} + 0.5 u_k.

StubWorld (a :class:`scaleframe.interfaces.EvaluationWorld`): a point robot on a plane whose
frame encodes its position (``frame_at``), so StubModel's latent is its true (x, y); an action
(v, w) moves it by (v, w) in one step, an obstacle is a disc, and a step may truncate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium import spaces


class StubModel:
    latent_dim = 2
    history_len = 2
    code_dim = 2
    image_size = 8
    d_max = 29
    v_min = -30.0
    place = None  # no place recognizer

    def encode(self, rgb) -> torch.Tensor:
        rgb = torch.as_tensor(np.asarray(rgb)).float()
        return rgb[..., :2].mean(dim=(1, 2)) / 10.0

    def describe(self, rgb) -> torch.Tensor:
        raise ValueError("the stub has no place recognizer")

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        return -2.0 * (z - z_goal).norm(dim=-1)

    def policy(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        return (z_goal - z).clamp(-1.0, 1.0)

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        return (z**2).sum(-1)

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        return history[:, -1:, :] + 0.5 * codes.cumsum(1)

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        return -0.5 * (u**2).sum(-1) - 0.5 * u.shape[-1] * math.log(2 * math.pi)


class MappingStub(StubModel):
    """The stub with a place recognizer, as building a map needs (it proposes the cross edges): a
    frame's descriptor is a Gaussian bump (sigma 1.05) at its latent, sampled on a 0.5 grid over
    the frames' range and normalized, so two frames' similarity is exp(-d^2 / 4.41), d their latent
    distance: 0.6 (``map.metric_place``) at d = 1.5, where V = -2 d is -3."""

    place = "a recognizer"
    _grid = torch.arange(-4.0, 30.01, 0.5)

    def describe(self, rgb) -> torch.Tensor:
        z = self.encode(rgb)
        bump_x, bump_y = (torch.exp(-(z[:, k, None] - self._grid) ** 2 / (2 * 1.05**2)) for k in (0, 1))
        d = (bump_x[:, :, None] * bump_y[:, None, :]).reshape(len(z), -1)
        return d / d.norm(dim=1, keepdim=True)


def frame_at(x: float, y: float, size: int = 8) -> np.ndarray:
    """A frame that the stub encodes to latent (x, y) (x, y in [0, 25])."""
    frame = np.zeros((size, size, 3), np.uint8)
    frame[..., 0], frame[..., 1] = round(x * 10), round(y * 10)
    return frame


@dataclass
class StubRoute:
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    length: float
    waypoints: np.ndarray


class StubGrid:
    """Every cell free, row y and column x from 0 to 25, the x axis (y = 0) the one path."""

    def __init__(self) -> None:
        self.free = np.ones((26, 26), bool)
        self.paths = np.zeros((26, 26), bool)
        self.paths[0] = True

    def to_world(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return np.stack([np.asarray(cols, float), np.asarray(rows, float)], -1)

    def is_free(self, xy: Any) -> bool:
        return True

    def on_path(self, xy: Any) -> bool:
        return abs(float(xy[1])) < 0.5


class StubWorld:
    """See the module doc. ``collide_at``: (x, y, r) discs that end a step in a collision;
    ``max_steps``: the world's own episode limit (``truncated``); ``geodesic``: report the
    straight-line distance to the goal as ``info["geodesic_to_goal"]``."""

    control_rate_hz = 5.0
    scenario = "stub"
    goal_radius = 1.0
    ground_truth = frozenset({"pose", "paths", "occupancy"})

    def __init__(self, max_steps: int = 1000, collide_at: tuple[tuple[float, float, float], ...] = (),
                 geodesic: bool = True) -> None:
        self.max_steps, self.collide_at, self.geodesic = max_steps, collide_at, geodesic
        self.observation_space = spaces.Dict({"rgb": spaces.Box(0, 255, (8, 8, 3), np.uint8),
                                              "odom": spaces.Box(-np.inf, np.inf, (3,), np.float32)})
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.grid = StubGrid()
        self.goal: tuple[float, float, float] | None = None
        self.route: StubRoute | None = None
        self.xy = np.zeros(2)
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        opts = dict(options or {})
        self.xy = np.array(opts.get("start", (0.0, 0.0, 0.0))[:2], float)
        self.goal = tuple(opts["goal"]) if "goal" in opts else None
        self.route = None
        if self.goal is not None:
            self.route = StubRoute((*self.xy, 0.0), self.goal, math.dist(self.xy, self.goal[:2]),
                                   np.array([self.xy, self.goal[:2]]))
        self.steps = 0
        return self._obs(), self._info(False)

    def step(self, action: np.ndarray):
        self.xy = np.clip(self.xy + np.asarray(action, float), 0.0, 25.0)
        self.steps += 1
        collision = any(math.dist(self.xy, (x, y)) <= r for x, y, r in self.collide_at)
        reached = self.goal is not None and math.dist(self.xy, self.goal[:2]) <= self.goal_radius
        return self._obs(), -1.0, bool(collision or reached), self.steps >= self.max_steps, self._info(collision)

    def close(self) -> None:
        pass

    @property
    def occupancy(self) -> StubGrid:
        return self.grid  # no novel obstacles: the discs of collide_at are not in the grid

    def pose(self) -> tuple[float, float, float]:
        return float(self.xy[0]), float(self.xy[1]), 0.0

    def render_at(self, pose: Any) -> np.ndarray:
        return frame_at(float(pose[0]), float(pose[1]))

    def unseen_condition_frames(self, data_poses: np.ndarray, seen_lighting: list[str], count: int, seed: int,
                                lighting: str, min_distance: float) -> dict[str, np.ndarray]:
        return {}

    def _obs(self) -> dict[str, np.ndarray]:
        return {"rgb": frame_at(*self.xy), "odom": np.array([*self.xy, 0.0], np.float32)}

    def _info(self, collision: bool) -> dict[str, Any]:
        info: dict[str, Any] = {"pose": np.array(self.pose()), "collision": collision}
        if self.goal is not None and self.geodesic:
            info["geodesic_to_goal"] = math.dist(self.xy, self.goal[:2])
        return info
