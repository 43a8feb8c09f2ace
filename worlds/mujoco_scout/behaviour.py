"""The behaviour policy that collects the offline data: a noisy teleoperator on the path network.

It stands in for the paper's human driver, who drove "both expert and collision trajectories":
it follows shortest routes between random points of the path network with a pure-pursuit
controller and noise on the steering, and now and then

- leaves the path to a free point a few metres beside it and comes back (so the data holds views
  from off the paths, which recovery needs to drive back from),
- turns sharply on the spot or reverses for a moment,
- and, in the trajectories marked ``collide``, heads for the nearest obstacle until it hits it.

Like a human operator it sees where the robot is (ground truth); nothing learned does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from scaleframe_worlds.mujoco_scout.config import BehaviourConfig

if TYPE_CHECKING:
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class RouteFollowingBehaviour:
    """``act(obs, info) -> [v, w]`` at the control rate; one instance per trajectory."""

    def __init__(self, env: ScoutMiniEnv, rng: np.random.Generator, config: BehaviourConfig,
                 collide: bool, duration_s: float) -> None:
        self.env, self.rng, self.cfg = env, rng, config
        self.dt = 1.0 / env.control_rate_hz
        self.v_cruise = float(rng.uniform(*config.speed_range))
        self.collide_at = float(rng.uniform(0.3, 0.7) * duration_s) if collide else math.inf
        self.time = 0.0
        self.noise = 0.0  # Ornstein-Uhlenbeck steering noise, rad/s
        self.mode = "route"
        self.mode_left = 0.0
        self.manoeuvre = (0.0, 0.0)
        self.target: np.ndarray | None = None  # excursion or crash target (x, y)
        self.waypoints = np.zeros((0, 2))
        self.progress = 0
        self._obstacles = self._obstacle_cells()

    # -- the start ---------------------------------------------------------------------------

    def start_pose(self) -> tuple[float, float, float]:
        from scaleframe_worlds.mujoco_scout.routes import sample_pose

        return sample_pose(self.rng, self.env.grid, on_path=True)

    # -- one control step --------------------------------------------------------------------

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        pose = np.asarray(info["pose"], dtype=np.float64)
        self.time += self.dt
        cfg = self.cfg
        self.noise += -self.noise * self.dt / cfg.noise_tau_s + cfg.steer_noise * math.sqrt(
            2 * self.dt / cfg.noise_tau_s) * float(self.rng.normal())

        if self.time >= self.collide_at and self.mode != "crash":
            self.mode, self.target = "crash", self._nearest_obstacle(pose)
        if self.mode == "route" and self.time > 1.0:
            self._maybe_start_event(pose)

        if self.mode in ("turn", "reverse"):
            self.mode_left -= self.dt
            if self.mode_left <= 0:
                self.mode = "route"
                self._new_route(pose)
            return np.array(self.manoeuvre, np.float32)
        if self.mode == "crash":
            assert self.target is not None
            v, w = self._pursue(pose, self.target, self.v_cruise, noise=0.0)
            return np.array([max(v, 0.3), w], np.float32)
        if self.mode == "excursion":
            assert self.target is not None
            self.mode_left -= self.dt
            if np.hypot(*(self.target - pose[:2])) < 0.8 or self.mode_left <= 0:
                self.mode = "route"
                self._new_route(pose, keep_goal=True)
            else:
                return self._safe(pose, self._pursue(pose, self.target, 0.7 * self.v_cruise))
        return self._safe(pose, self._follow_route(pose))

    def _safe(self, pose: np.ndarray, command: tuple[float, float]) -> np.ndarray:
        """A careful driver brakes before an obstacle: collisions happen only when planned."""
        v, w = command
        for horizon in (0.4, 0.8, 1.2):
            yaw = pose[2] + w * horizon
            ahead = pose[:2] + v * horizon * np.array([math.cos(yaw), math.sin(yaw)])
            if not self.env.grid.is_free(ahead):
                if self.mode == "excursion":  # give up the excursion, go back to the route
                    self.mode = "route"
                    self._new_route(pose, keep_goal=True)
                return np.array([0.0, w if abs(w) > 0.3 else math.copysign(0.8, w or 1.0)], np.float32)
        return np.array([v, w], np.float32)

    # -- route following ---------------------------------------------------------------------

    def _new_route(self, pose: np.ndarray, keep_goal: bool = False) -> None:
        from scaleframe_worlds.mujoco_scout.routes import sample_pose

        goal = self.waypoints[-1] if keep_goal and len(self.waypoints) else None
        for _ in range(10):
            if goal is None:
                gx, gy, _ = sample_pose(self.rng, self.env.grid, on_path=True)
                goal = np.array([gx, gy])
                if np.hypot(*(goal - pose[:2])) < self.cfg.min_leg_m * self.env.config.scale:
                    goal = None
                    continue
            route = self.env.planner.route(pose[:2], goal)
            if route is not None and len(route.waypoints) >= 2:
                self.waypoints, self.progress = _densify(route.waypoints, 0.5), 0
                return
            goal = None
        self.waypoints, self.progress = np.array([pose[:2], pose[:2]]), 0

    def _follow_route(self, pose: np.ndarray) -> tuple[float, float]:
        if len(self.waypoints) == 0 or np.hypot(*(self.waypoints[-1] - pose[:2])) < 1.0:
            self._new_route(pose)
        # advance along the route to the first waypoint at least the lookahead away
        while self.progress < len(self.waypoints) - 1 and np.hypot(
                *(self.waypoints[self.progress] - pose[:2])) < self.cfg.lookahead_m:
            self.progress += 1
        return self._pursue(pose, self.waypoints[self.progress], self.v_cruise)

    def _pursue(self, pose: np.ndarray, target: np.ndarray, v_cruise: float,
                noise: float | None = None) -> tuple[float, float]:
        d = target - pose[:2]
        error = _wrap(math.atan2(d[1], d[0]) - pose[2])
        w = self.cfg.heading_gain * error + (self.noise if noise is None else noise)
        # slow down in bends and turn on the spot when facing away, as a driver would
        v = v_cruise * max(0.0, math.cos(error)) if abs(error) < 1.2 else 0.0
        w_max, v_max = self.env.w_max, self.env.v_max
        return float(np.clip(v, -v_max, v_max)), float(np.clip(w, -w_max, w_max))

    # -- events --------------------------------------------------------------------------------

    def _maybe_start_event(self, pose: np.ndarray) -> None:
        cfg, rng = self.cfg, self.rng
        draw = rng.random()
        p_excursion, p_turn, p_reverse = (cfg.excursion_per_min * self.dt / 60, cfg.sharp_turn_per_min
                                          * self.dt / 60, cfg.reverse_per_min * self.dt / 60)
        if draw < p_excursion:
            target = self._beside_path(pose)
            if target is not None:
                self.mode, self.target, self.mode_left = "excursion", target, 12.0
        elif draw < p_excursion + p_turn:
            w = float(rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 1.8))
            self.mode, self.manoeuvre, self.mode_left = "turn", (0.0, w), float(rng.uniform(1.0, 2.5))
        elif draw < p_excursion + p_turn + p_reverse:
            v = -float(rng.uniform(0.3, 0.7))
            self.mode, self.manoeuvre, self.mode_left = "reverse", (v, 0.0), float(rng.uniform(1.0, 2.0))

    def _beside_path(self, pose: np.ndarray) -> np.ndarray | None:
        lo, hi = self.cfg.excursion_m
        for _ in range(8):
            side = self.rng.choice([-1.0, 1.0]) * math.pi / 2 + self.rng.uniform(-0.6, 0.6)
            dist = self.rng.uniform(lo, hi)
            heading = pose[2] + side
            p = pose[:2] + dist * np.array([math.cos(heading), math.sin(heading)])
            if self.env.grid.is_free(p) and not self.env.grid.on_path(p):
                return p
        return None

    def _obstacle_cells(self) -> np.ndarray:
        mask = self.env.layout.obstacle_mask().astype(bool)
        # the boundary fence counts only where nothing else is near: prefer real obstacles
        inner = mask.copy()
        inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
        rows, cols = np.nonzero(inner if inner.any() else mask)
        return self.env.grid.to_world(rows, cols)

    def _nearest_obstacle(self, pose: np.ndarray) -> np.ndarray:
        d = np.hypot(*(self._obstacles - pose[:2]).T)
        near = np.flatnonzero(d < max(np.min(d) + 3.0, 1.0))
        return self._obstacles[int(self.rng.choice(near))]



def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m along a polyline, so the pursuit point slides along its segments
    instead of jumping from corner to corner (which would let the robot drift off the path)."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.asarray(out)
