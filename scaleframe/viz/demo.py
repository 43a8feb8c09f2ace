"""A small synthetic trial to see the visualizer without a trained bundle (tests, benchmark).

The real MuJoCo world, a short map laid along one of its routes, and a stand-in model that
reads the simulator's ground truth instead of learning: the latent of a frame is the robot's
(x, y), V is minus twice the distance, the policy steers toward the target position, the novelty of
a latent is its squared distance to the nearest map node, and psi moves by the codes. Started
beside the route it is lost, recovers toward the map, and follows the route, so every layer of
the scene appears within a few seconds. It is a demo and a test fixture, not navigation: nothing
here is learned from images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from scaleframe.interfaces import EvaluationWorld
from scaleframe.navigation.config import NavigationConfig, RecoveryConfig
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.navigation.trial import TrialResult, run_trial


class GroundTruthStandIn:
    """A :class:`scaleframe.interfaces.DeployedModel` whose latent is the robot's ground-truth
    position (see the module doc)."""

    latent_dim = 2
    history_len = 2
    code_dim = 2
    image_size = 64
    d_max = 29  # V about -2 a metre: goals beyond 15 m are "nowhere near", V_min = -30
    v_min = -30.0
    place = None  # no place recognizer: the demo localizes by V

    def __init__(self, world: EvaluationWorld, goal_rgb: np.ndarray, goal_xy: np.ndarray, nodes_xy: np.ndarray) -> None:
        self.world, self.goal_rgb = world, goal_rgb
        self.goal_xy = torch.as_tensor(goal_xy, dtype=torch.float32)
        self.nodes = torch.as_tensor(nodes_xy, dtype=torch.float32)

    def encode(self, rgb: Any) -> torch.Tensor:
        here = torch.tensor(self.world.pose()[:2], dtype=torch.float32)
        # the goal image is the one frame that does not show where the robot is
        return torch.stack([self.goal_xy if np.array_equal(img, self.goal_rgb) else here for img in np.asarray(rgb)])

    def describe(self, rgb: Any) -> torch.Tensor:
        raise ValueError("the ground-truth stand-in has no place recognizer")

    def value(self, z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        return -2.0 * (z - z_goal).norm(dim=-1)  # about two steps a metre

    def policy(self, z: torch.Tensor, z_goal: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        yaw = self.world.pose()[2]  # every row steers from the robot's current heading
        d = z_goal - z
        err = torch.remainder(torch.atan2(d[:, 1], d[:, 0]) - yaw + math.pi, 2 * math.pi) - math.pi
        v = (0.8 * d.norm(dim=-1)).clamp(0.0, 1.0) * torch.cos(err).clamp(min=0.0)
        return torch.stack([v, (2.0 * err).clamp(-1.5, 1.5)], -1)

    def novelty(self, z: torch.Tensor) -> torch.Tensor:
        return torch.cdist(z.reshape(-1, 2), self.nodes).min(1).values.reshape(z.shape[:-1]) ** 2

    def rollout(self, history: torch.Tensor, codes: torch.Tensor) -> torch.Tensor:
        return history[:, -1:, :] + codes.cumsum(1)  # z_k = z_{k-1} + u_k (metres)

    def prior_log_prob(self, u: torch.Tensor) -> torch.Tensor:
        return -0.5 * (u**2).sum(-1) - 0.5 * u.shape[-1] * math.log(2 * math.pi)


@dataclass
class Demo:
    world: EvaluationWorld
    navigator: Navigator
    tmap: TopologicalMap
    goal_rgb: np.ndarray
    options: dict[str, Any]
    seed: int


def _along(points: np.ndarray, spacing: float) -> np.ndarray:
    """Poses (x, y, yaw) every ``spacing`` m along a polyline."""
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    out = []
    for s in np.arange(0.0, cum[-1] + 1e-9, spacing):
        i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
        f = (s - cum[i]) / max(lengths[i], 1e-9)
        xy = points[i] + f * seg[i]
        out.append((xy[0], xy[1], math.atan2(seg[i, 1], seg[i, 0])))
    return np.asarray(out, np.float64)


def build_demo(pm: Any, scenario: str = "garden", scale: float = 0.2, lost_start: bool = False,
               seed: int = 0, max_steps: int = 60) -> Demo:
    """The world (built through the registry of ``pm``), a map along a medium route, the stand-in
    model and a navigator with recovery."""
    from scaleframe.evaluation.world import build_world, evaluation_world

    world = evaluation_world(build_world(pm, scenario, {"scale": scale}), scenario)
    world.reset(seed=seed, options={"difficulty": "medium"})
    route = world.route
    assert route is not None
    poses = _along(np.asarray(route.waypoints), 1.0)
    rgb = np.stack([world.render_at(p) for p in poses])
    m = len(poses)
    edges = np.array([(i, i + 1) for i in range(m - 1)] + [(i + 1, i) for i in range(m - 1)], np.int64)
    latents = torch.as_tensor(poses[:, :2], dtype=torch.float32)
    weights = 2.0 * np.hypot(*(poses[edges[:, 1], :2] - poses[edges[:, 0], :2]).T).astype(np.float32)
    tmap = TopologicalMap(latents, np.arange(m), np.zeros(m, np.int64), poses.astype(np.float32),
                          poses.astype(np.float32), edges, weights, rgb)
    goal = tuple(float(v) for v in route.goal)
    goal_rgb = world.render_at(goal)
    model = GroundTruthStandIn(world, goal_rgb, np.asarray(goal[:2]), poses[:, :2])
    # lost beyond 2 m from every node (V < -4), so a start 3 m beside the route is lost
    nav = NavigationConfig(v_loc=-4.0, max_steps=max_steps, v_reached=-1.5, v_arrive=-1.0)
    planner = pm.build("planner", "random")
    keep = bool(pm.hook.scaleframe_plan_chosen.get_hookimpls())
    recovery = Recovery(model, planner, RecoveryConfig(), nav.v_loc, keep_candidates=keep)
    start = tuple(float(v) for v in route.start)
    if lost_start:
        x, y, yaw = start
        start = (x - 3.0 * math.sin(yaw), y + 3.0 * math.cos(yaw), yaw)  # 3 m to the left of the route
    options = {"start": start, "goal": goal}
    return Demo(world, Navigator(model, tmap, nav, recovery), tmap, goal_rgb, options, seed)


def run_demo(demo: Demo, hook: Any) -> TrialResult:
    return run_trial(demo.world, demo.navigator, hook, demo.options, demo.seed, trial_id="demo",
                     method="stand-in (ground truth)", world_name=demo.world.scenario, goal_rgb=demo.goal_rgb)
