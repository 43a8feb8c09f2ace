"""The behaviour policy that collects the offline data: a noisy teleoperator on the path network.

It stands in for the paper's human driver, who drove "both expert and collision trajectories".
One policy drives one whole recording of a collection (:mod:`scaleframe.data.collect`): a
continuous drive, never reset, that the collection writes in chunks. With ``route = "tour"`` (the
default) it drives the world's tour of the paths (:meth:`ScoutMiniEnv.path_tour`: every segment once
each way, turning at junctions and turning around on the spot at dead ends and at some junctions)
from the tour's start, lap after lap, holding back its manoeuvres while it is behind the pace
``tour_speed``, so a recording long enough drives the whole network both ways in its lighting.
With ``route = "random"`` it follows shortest routes between random points of the paths. It
steers with a pure-pursuit controller and noise on the steering, picks another cruise speed now
and then, and now and then

- leaves the path to a free point a few metres beside it and comes back (so the data holds views
  from off the paths, which recovery needs to drive back from),
- turns sharply on the spot or reverses for a moment,
- and, when the collection plans a collision chunk (:meth:`RouteFollowingBehaviour.crash_after`),
  heads for the nearest obstacle until it hits it.

After any collision it backs off as a driver would: straight away from what it hit (1-2 m), then
turns on the spot until the obstacle is off to its side, and drives back on the paths to where it
left its route. Otherwise it gives way to the shuttle bus and the pedestrians, stepping off their
line until they have passed (the tour drives the middle of the roads, where the bus runs).

How many minutes cover the paths: one lap in each of the two lightings at the pace ``tour_speed``
(0.45 m/s) takes 70 minutes in the garden (946 m tour, 472 m of paths), 120 in the office park
(1,618 m, 792 m) and 135 in the plaza (1,817 m, 908 m); the drive is faster than that pace, so
fewer suffice. Measured with ``scaleframe collect --world W --minutes M --workers 2 --seed 0`` and
``scaleframe data info --json`` (key ``coverage``), the lowest of the four shares (forward and
backward in each lighting): the garden 97.7 % at 45 minutes, 100 % at 70 (also with ``--seed 1``);
the office park 89.4 % at 80, 100 % at 90 and 120; the plaza 96.9 % at 100, 99.9 % at 110 and 135.
Collisions nobody planned ended 0 of the garden's 60 chunks at 70 minutes, 1 of the office park's
101 and 5 of the plaza's 118 (a pedestrian or the bus, or a turn on the spot beside something).

Like a human operator it sees where the robot is (ground truth); nothing learned does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from scaleframe_worlds.mujoco_scout.config import BehaviourConfig

if TYPE_CHECKING:
    from scaleframe_worlds.mujoco_scout.config import ScoutWorldConfig
    from scaleframe_worlds.mujoco_scout.layout import Layout
    from scaleframe_worlds.mujoco_scout.routes import OccupancyGrid, PathTour, RoutePlanner


class TouredWorld(Protocol):
    """What the behaviour reads of the world it drives (the simulated Scout's ``ScoutMiniEnv``)."""

    config: ScoutWorldConfig
    control_rate_hz: float
    layout: Layout
    grid: OccupancyGrid
    planner: RoutePlanner
    v_max: float
    w_max: float

    def path_tour(self) -> PathTour:
        ...

    def movers(self, ahead_s: Sequence[float]) -> np.ndarray:
        ...

REACH_M = 0.7  # a turning point of the tour counts as reached this close
STOP_TIMEOUT_S = 10.0  # ... or passed when the driver could not reach it in this long
TOUR_CHUNK = 100  # tour points added to the route at a time
GIVE_WAY_AHEAD_S = np.arange(1, 25) * 0.25  # how far ahead the driver watches the bus and pedestrians
GIVE_WAY_GAP_M = 0.5  # ... keeping at least this between them and the robot's footprint
GIVE_WAY_CLEAR_S = 1.0  # back to the route once nothing has come near for this long
SPEED_SPELL_S = (40.0, 110.0)  # the driver keeps a cruise speed this long (drawn), then draws another
BACKOFF_M = (1.0, 2.0)  # after a collision the driver backs straight away this far (drawn) ...
BACKOFF_SPEED = 0.4  # m/s ...
BACKOFF_TURN_W = 1.0  # rad/s, then turns on the spot until the obstacle is off to its side ...
BACKOFF_TURN_S = 3.0  # ... for at most this long, and drives back to where it left its route


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class RouteFollowingBehaviour:
    """``act(obs, info) -> [v, w]`` at the control rate; one instance drives one whole recording.

    With the tour it starts at the tour's start and drives it on and on, lap after lap. It crashes
    when told (:meth:`crash_after`), and after any collision (``info["collision"]``) it backs off
    and goes back to its route where it left it.
    """

    def __init__(self, env: TouredWorld, rng: np.random.Generator, config: BehaviourConfig) -> None:
        self.env, self.rng, self.cfg = env, rng, config
        self.dt = 1.0 / env.control_rate_hz
        self.v_cruise = float(rng.uniform(*config.speed_range))
        self.speed_until = float(rng.uniform(*SPEED_SPELL_S))  # when the driver picks another cruise speed
        self.collide_at = math.inf
        self.time = 0.0
        self.noise = 0.0  # Ornstein-Uhlenbeck steering noise, rad/s
        self.mode = "route"
        self.mode_left = 0.0
        self.manoeuvre = (0.0, 0.0)
        self.target: np.ndarray | None = None  # excursion or crash target (x, y)
        # backing off after a collision: where it hit, how far to back away, and the way to go
        self.backoff_from = np.zeros(2)
        self.backoff_m = 0.0
        self.backoff_v = 0.0
        self.backoff_w = 0.0
        self.backoff_obstacle = np.zeros(2)
        # the route ahead: points at most 0.5 m apart, whether the drive turns sharply at each
        # (reach it before turning), and the distance along the route to each
        self.waypoints = np.zeros((0, 2))
        self.stops = np.zeros(0, bool)
        self.along = np.zeros(0)
        self.progress = 0  # the route point pursued now
        self.progress_since = 0.0  # when progress last moved on
        self.detour: np.ndarray | None = None  # back to the route after an excursion or a collision
        self.detour_progress = 0
        # stepping aside for a moving thing: (which, side of its line) and since when it is clear
        self.give_way: tuple[int, float] | None = None
        self.clear_since = 0.0
        self.v_last = 0.0
        self._movers = np.zeros((len(GIVE_WAY_AHEAD_S), 0, 5))
        self._obstacles = self._obstacle_cells()
        self._all_obstacles: np.ndarray | None = None
        self.in_contact = False  # the last step ended touching something
        self._start: tuple[float, float, float] | None = None
        self.tour = env.path_tour() if config.route == "tour" else None
        if self.tour is not None:
            self.tour_next = 0  # the next tour point to add to the route
            p = self.tour.points[0] + rng.uniform(-0.2, 0.2, 2)
            self._start = (float(p[0]), float(p[1]), _wrap(self.tour.heading(0) + float(rng.uniform(-0.5, 0.5))))
            self._extend(np.asarray(self._start))

    def crash_after(self, seconds: float | None) -> None:
        """Head for the nearest obstacle ``seconds`` from now, until it is hit; None calls a crash off."""
        self.collide_at = math.inf if seconds is None else self.time + float(seconds)
        if seconds is None and self.mode == "crash":
            self.mode = "rejoin"  # back to the route on the next step

    # -- the start ---------------------------------------------------------------------------

    def start_pose(self) -> tuple[float, float, float]:
        from scaleframe_worlds.mujoco_scout.routes import sample_pose

        if self._start is None:
            self._start = sample_pose(self.rng, self.env.grid, on_path=True)
        return self._start

    # -- one control step --------------------------------------------------------------------

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        pose = np.asarray(info["pose"], dtype=np.float64)
        hit = bool(info.get("collision", False))
        if hit and not self.in_contact:
            self._start_backoff(pose)  # a new collision: whatever the driver was doing, it backs off
        self.in_contact = hit
        command = self._act(pose)
        self.v_last = float(command[0])
        return command

    def _act(self, pose: np.ndarray) -> np.ndarray:
        self.time += self.dt
        cfg = self.cfg
        self.noise += -self.noise * self.dt / cfg.noise_tau_s + cfg.steer_noise * math.sqrt(
            2 * self.dt / cfg.noise_tau_s) * float(self.rng.normal())
        if self.time >= self.speed_until:
            self.v_cruise = float(self.rng.uniform(*cfg.speed_range))
            self.speed_until = self.time + float(self.rng.uniform(*SPEED_SPELL_S))

        if self.mode == "rejoin":
            self._back_to_route(pose)
        if self.time >= self.collide_at and self.mode != "crash":
            self.mode, self.target = "crash", self._nearest_obstacle(pose)
        backing = self.mode in ("backoff", "turn_away")
        if self.mode != "crash" and not backing and self._watch_movers(pose):
            # something is coming: no manoeuvre now, step aside (see _follow_route)
            if self.mode == "excursion":
                self._back_to_route(pose)
            self.mode = "route"
        # no manoeuvre on the way back from an excursion, while giving way, or when behind
        if (self.mode == "route" and self.time > 1.0 and self.detour is None and self.give_way is None
                and not self._behind()):
            self._maybe_start_event(pose)

        if self.mode == "backoff":
            self.mode_left -= self.dt
            if np.hypot(*(pose[:2] - self.backoff_from)) < self.backoff_m and self.mode_left > 0:
                return np.array([self.backoff_v, 0.0], np.float32)
            # backed away: turn on the spot, the short way, until the obstacle is off to the side
            self.backoff_w = -math.copysign(BACKOFF_TURN_W, self._bearing(pose, self.backoff_obstacle) or 1.0)
            self.mode, self.mode_left = "turn_away", BACKOFF_TURN_S
        if self.mode == "turn_away":
            self.mode_left -= self.dt
            if abs(self._bearing(pose, self.backoff_obstacle)) < math.pi / 2 and self.mode_left > 0:
                return np.array([0.0, self.backoff_w], np.float32)
            self._back_to_route(pose)  # where the route was left, on the paths
        if self.mode in ("turn", "reverse"):
            self.mode_left -= self.dt
            if self.mode_left <= 0:
                self.mode = "route"  # and on along the route from where it is
            return np.array(self.manoeuvre, np.float32)
        if self.mode == "crash":
            assert self.target is not None
            v, w = self._pursue(pose, self.target, self.v_cruise, noise=0.0)
            return np.array([max(v, 0.3), w], np.float32)
        if self.mode == "excursion":
            assert self.target is not None
            self.mode_left -= self.dt
            if np.hypot(*(self.target - pose[:2])) < 0.8 or self.mode_left <= 0:
                self._back_to_route(pose)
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
                    self._back_to_route(pose)
                return np.array([0.0, w if abs(w) > 0.3 else math.copysign(0.8, w or 1.0)], np.float32)
        return np.array([v, w], np.float32)

    # -- after a collision ----------------------------------------------------------------------

    def _start_backoff(self, pose: np.ndarray) -> None:
        """Back straight away from what was hit (reversing after driving into it, forward after
        backing into it), ``BACKOFF_M`` m, then turn away and go back to the route."""
        self.mode, self.target, self.collide_at = "backoff", None, math.inf
        self.detour, self.give_way = None, None
        obstacle = self._nearest(pose, all_obstacles=True)
        if abs(self.v_last) > 0.05:
            forward = self.v_last < 0
        else:  # it was standing: away from the nearest obstacle
            forward = math.cos(self._bearing(pose, obstacle)) < 0
        speed = min(BACKOFF_SPEED, self.env.v_max)
        self.backoff_from, self.backoff_obstacle = pose[:2].copy(), obstacle
        self.backoff_m = float(self.rng.uniform(*BACKOFF_M))
        self.backoff_v = speed if forward else -speed
        self.mode_left = self.backoff_m / speed + 2.0  # given up after this, blocked or not

    def _bearing(self, pose: np.ndarray, point: np.ndarray) -> float:
        """Angle of ``point`` from the robot's heading, in [-pi, pi)."""
        d = point - pose[:2]
        return _wrap(math.atan2(d[1], d[0]) - pose[2])

    # -- route following ---------------------------------------------------------------------

    def _behind(self) -> bool:
        """Behind the pace ``tour_speed`` along the tour (with a 10 % margin): no excursions or
        manoeuvres then, so that a recording of a given length drives at least so much of the tour."""
        if self.tour is None or len(self.along) == 0:
            return False
        driven = self.along[self.progress] - self.cfg.lookahead_m
        return driven < 1.1 * self.cfg.tour_speed * self.time

    def _extend(self, pose: np.ndarray) -> None:
        """Add the next stretch of the route: more of the tour, or a route to a random goal."""
        if self.tour is not None:
            n = len(self.tour.points)
            ks = np.arange(self.tour_next, self.tour_next + TOUR_CHUNK)
            points, stops = self.tour.points[ks % n], self.tour.stop[ks % n]
            self.tour_next += TOUR_CHUNK
        else:
            points = self._random_leg(self.waypoints[-1] if len(self.waypoints) else pose[:2])
            stops = np.zeros(len(points), bool)
        if len(self.waypoints):
            gaps = np.hypot(*np.diff(np.vstack([self.waypoints[-1:], points]), axis=0).T)
            along = self.along[-1] + np.cumsum(gaps)
        else:
            along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
        self.waypoints = np.vstack([self.waypoints, points])
        self.stops = np.concatenate([self.stops, stops])
        self.along = np.concatenate([self.along, along])

    def _random_leg(self, start: np.ndarray) -> np.ndarray:
        from scaleframe_worlds.mujoco_scout.routes import sample_pose

        for _ in range(10):
            gx, gy, _ = sample_pose(self.rng, self.env.grid, on_path=True)
            goal = np.array([gx, gy])
            if np.hypot(*(goal - start)) < self.cfg.min_leg_m * self.env.config.scale:
                continue
            route = self.env.planner.route(start, goal)
            if route is not None and len(route.waypoints) >= 2:
                return _densify(route.waypoints, 0.5)[1:]
        return np.array([start, start])

    def _back_to_route(self, pose: np.ndarray) -> None:
        """Leave the excursion: a shortest route on the paths back to where the route was left."""
        self.mode = "route"
        route = self.env.planner.route(pose[:2], self.waypoints[self.progress])
        self.detour = _densify(route.waypoints, 0.5) if route is not None else None
        self.detour_progress = 0
        self.progress_since = self.time

    def _follow_route(self, pose: np.ndarray) -> tuple[float, float]:
        look = self.cfg.lookahead_m
        if self.detour is not None:
            if np.hypot(*(self.detour[-1] - pose[:2])) < 1.0:
                self.detour = None
            else:
                while self.detour_progress < len(self.detour) - 1 and np.hypot(
                        *(self.detour[self.detour_progress] - pose[:2])) < look:
                    self.detour_progress += 1
                return self._pursue_giving_way(pose, self.detour[self.detour_progress])
        if self.progress >= len(self.waypoints) - 2 * look / 0.5:
            self._extend(pose)
        # advance along the route to the first point at least the lookahead away, but not past a
        # turning point before it is reached (or the driver spent too long trying)
        while self.progress < len(self.waypoints) - 1:
            gap = np.hypot(*(self.waypoints[self.progress] - pose[:2]))
            if gap >= look or (self.stops[self.progress] and gap > REACH_M
                               and self.time - self.progress_since < STOP_TIMEOUT_S):
                break
            self.progress += 1
            self.progress_since = self.time
        return self._pursue_giving_way(pose, self.waypoints[self.progress])

    # -- the shuttle bus and the pedestrians ---------------------------------------------------

    def _watch_movers(self, pose: np.ndarray) -> bool:
        """Whether the robot must give way to a moving thing now; updates ``give_way``.

        A careful driver looks ``GIVE_WAY_AHEAD_S`` ahead: where the bus and the pedestrians will
        be (the bus keeps to its loop, a pedestrian to its walk) against where the robot will be if
        it stays or drives on. When one would come within ``GIVE_WAY_GAP_M``, it steps aside, off
        that one's line, and goes back to the route once its route point has been clear a while.
        """
        from scaleframe_worlds.mujoco_scout.routes import ROBOT_RADIUS

        self._movers = movers = self.env.movers(GIVE_WAY_AHEAD_S)
        if movers.shape[1] == 0:
            return False
        heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
        stay = np.broadcast_to(pose[:2], (len(GIVE_WAY_AHEAD_S), 2))
        drive_on = pose[:2] + heading * self.v_last * np.minimum(GIVE_WAY_AHEAD_S, 2.0)[:, None]
        limit = ROBOT_RADIUS + GIVE_WAY_GAP_M
        if self.give_way is None:
            gaps = np.minimum(_gaps(movers, stay), _gaps(movers, drive_on))
            if gaps.min() >= limit:
                return False
            t, k = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
            x, y, yaw = movers[t, k, :3]
            normal = np.array([-math.sin(yaw), math.cos(yaw)])
            lateral = float(normal @ (pose[:2] - (x, y)))
            if abs(lateral) < 0.3:  # right on its line: to the robot's right
                lateral = float(normal @ np.array([heading[1], -heading[0]])) or 1.0
            self.give_way, self.clear_since = (int(k), math.copysign(1.0, lateral)), self.time
            return True
        route_point = self.detour[self.detour_progress] if self.detour is not None else self.waypoints[self.progress]
        back = np.broadcast_to(route_point, stay.shape)
        if min(_gaps(movers, stay).min(), _gaps(movers, back).min()) < limit:
            self.clear_since = self.time
        elif self.time - self.clear_since >= GIVE_WAY_CLEAR_S:
            self.give_way = None
            return False
        return True

    def _pursue_giving_way(self, pose: np.ndarray, target: np.ndarray) -> tuple[float, float]:
        """Pursue ``target``, or the point beside it off the line of the mover given way to (or
        stand, when nowhere beside it is free)."""
        if self.give_way is None:
            return self._pursue(pose, target, self.v_cruise)
        from scaleframe_worlds.mujoco_scout.routes import ROBOT_RADIUS

        k, side = self.give_way
        gaps = _gaps(self._movers[:, k:k + 1], np.broadcast_to(pose[:2], (len(GIVE_WAY_AHEAD_S), 2)))
        x, y, yaw, _, half_w = self._movers[int(np.argmin(gaps[:, 0])), k]
        normal = side * np.array([-math.sin(yaw), math.cos(yaw)])
        need = half_w + ROBOT_RADIUS + GIVE_WAY_GAP_M + 0.3 - float(normal @ (target - (x, y)))
        for share in (1.0, 0.75, 0.5):
            aside = target + normal * max(0.0, need) * share
            if self.env.grid.is_free(aside):
                return self._pursue(pose, aside, self.v_cruise)
        return 0.0, 0.0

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
        """A free point off the paving, about ``excursion_m`` beside the robot, in sight of it."""
        lo, hi = self.cfg.excursion_m
        grid = self.env.grid
        for _ in range(8):
            side = self.rng.choice([-1.0, 1.0]) * math.pi / 2 + self.rng.uniform(-0.6, 0.6)
            dist = self.rng.uniform(lo, hi)
            heading = pose[2] + side
            way = np.array([math.cos(heading), math.sin(heading)])
            # walk out that way while it is free: from the middle of a wide road (where the tour
            # drives) ``dist`` may still be on the paving: then ``dist`` beyond its edge, or as far
            # as it is free
            edge = last = None
            for r in np.arange(0.5, hi + 8.01, 0.5):
                p = pose[:2] + r * way
                if not grid.is_free(p):
                    break
                last = r
                if edge is None and not grid.on_path(p):
                    edge = r
                if edge is not None and r >= (dist if edge <= dist else edge + dist):
                    break
            if edge is not None and last is not None and last >= edge + 0.5:
                return pose[:2] + last * way
        return None

    def _obstacle_cells(self) -> np.ndarray:
        mask = self.env.layout.obstacle_mask().astype(bool)
        # the boundary fence counts only where nothing else is near: prefer real obstacles
        inner = mask.copy()
        inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
        rows, cols = np.nonzero(inner if inner.any() else mask)
        return self.env.grid.to_world(rows, cols)

    def _nearest(self, pose: np.ndarray, all_obstacles: bool = False) -> np.ndarray:
        """The obstacle cell nearest the robot: of the real obstacles, or of everything (the fence too)."""
        if all_obstacles and self._all_obstacles is None:
            rows, cols = np.nonzero(self.env.layout.obstacle_mask())
            self._all_obstacles = self.env.grid.to_world(rows, cols)
        cells = self._all_obstacles if all_obstacles else self._obstacles
        assert cells is not None
        return cells[int(np.argmin(np.hypot(*(cells - pose[:2]).T)))]

    def _nearest_obstacle(self, pose: np.ndarray) -> np.ndarray:
        d = np.hypot(*(self._obstacles - pose[:2]).T)
        near = np.flatnonzero(d < max(np.min(d) + 3.0, 1.0))
        return self._obstacles[int(self.rng.choice(near))]



def _gaps(movers: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``[T, K]`` distances from ``points`` ``[T, 2]`` (the robot's centre at each time) to the
    footprints ``movers`` ``[T, K, 5]`` (x, y, yaw, half length, half width)."""
    d = points[:, None, :] - movers[..., :2]
    c, s = np.cos(movers[..., 2]), np.sin(movers[..., 2])
    along = np.maximum(np.abs(d[..., 0] * c + d[..., 1] * s) - movers[..., 3], 0.0)
    across = np.maximum(np.abs(-d[..., 0] * s + d[..., 1] * c) - movers[..., 4], 0.0)
    return np.hypot(along, across)


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m along a polyline, so the pursuit point slides along its segments
    instead of jumping from corner to corner (which would let the robot drift off the path)."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / spacing)))
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.asarray(out)
