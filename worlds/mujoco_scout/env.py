"""The gymnasium environment: the Scout mini driving in one scenario at 5 Hz.

One control step holds the command (v, w) for ``1 / control_rate_hz`` seconds of physics, then
renders the forward camera. Rewards are the paper's (Sec. III-A): -1 a step, 0 on reaching the
goal, -10 on a collision; both end the episode. ``info`` carries ground truth for evaluation
only: ``pose``, ``collision`` and, once a goal is set, ``geodesic_to_goal``.

Reset options (all optional): ``lighting`` (a preset), ``slip``, ``actuator_noise``,
``odom_noise`` (strengths in [0, 1]), ``start`` and ``goal`` (poses), ``difficulty`` (sample a
start / goal pair: easy, medium, hard), ``start_off_path`` (bool), ``obstacles`` (a count to
place on the route, or a list of (x, y, yaw) / (x, y, yaw, kind) tuples), ``max_steps`` (this
episode's time limit in control steps, default ``world.max_steps``: a trial sets its own).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from scaleframe_worlds.mujoco_scout.arena import (
    BUS_SIZE,
    BUS_SPEED,
    HIDDEN_Z,
    SKY_HORIZON,
    SKY_TOP,
    WALK_SPEED,
    Arena,
)
from scaleframe_worlds.mujoco_scout.conditions import (
    Drive,
    SkyTexture,
    apply_lighting,
    check_lighting,
)
from scaleframe_worlds.mujoco_scout.config import (
    DATA_LIGHTING,
    SCENARIOS,
    ScoutWorldConfig,
    config_from_kwargs,
)
from scaleframe_worlds.mujoco_scout.layout import Block, make_layout
from scaleframe_worlds.mujoco_scout.rendering import make_renderer, render, upload_texture
from scaleframe_worlds.mujoco_scout.robot.scout_mini import SCOUT_MINI
from scaleframe_worlds.mujoco_scout.routes import (
    OccupancyGrid,
    PathTour,
    Route,
    RoutePlanner,
    path_network,
    path_tour,
    sample_pose,
    sample_route,
)

from scaleframe.errors import ConfigError

Pose = tuple[float, float, float]
RESET_OPTIONS = ("lighting", "slip", "actuator_noise", "odom_noise", "start", "goal",
                 "difficulty", "start_off_path", "obstacles", "max_steps")
COLLISION_REWARD, STEP_REWARD, GOAL_REWARD = -10.0, -1.0, 0.0
WALKER_RADIUS = 0.22  # m, of the pedestrians' capsule (arena.py)


class ScoutMiniEnv(gymnasium.Env):
    """One scenario of the Scout mini: a :class:`scaleframe.interfaces.EvaluationWorld` (ground truth
    for an evaluation) and a :class:`scaleframe.interfaces.CollectingWorld` (it drives itself)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}
    data_lighting: tuple[str, ...] = DATA_LIGHTING
    #: the ground truth an evaluation's diagnostic rows may read (scaleframe.interfaces.GROUND_TRUTH)
    ground_truth: frozenset[str] = frozenset({"pose", "paths", "occupancy", "movers"})

    def __init__(self, scenario: str = "garden", config: ScoutWorldConfig | None = None,
                 render_mode: str | None = None, **settings: Any) -> None:
        if scenario not in SCENARIOS:
            raise ConfigError(f"world {scenario!r} is not a scenario; use one of "
                              f"{', '.join(SCENARIOS)}")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode {render_mode!r} is not supported; use 'rgb_array'")
        self.config = cfg = config_from_kwargs(config, settings)
        self.scenario, self.render_mode = scenario, render_mode
        self.control_rate_hz = cfg.control_rate_hz
        self.layout = make_layout(scenario, cfg.scale, cfg.world_seed)
        self.arena = Arena(self.layout, cfg.image_size, cfg.pedestrians, cfg.shuttle,
                           cfg.obstacle_pool)
        root = self.arena.mjcf_model
        self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        self.model.opt.timestep = cfg.physics_dt
        self.data = mujoco.MjData(self.model)
        self._probe = mujoco.MjData(self.model)  # for render_at: the episode's data stays put
        self.n_substeps = max(1, round(1.0 / (cfg.control_rate_hz * cfg.physics_dt)))
        self.control_dt = self.n_substeps * cfg.physics_dt
        self._index_model()

        self.grid = OccupancyGrid.from_layout(self.layout)
        self._occupancy = self.grid  # the episode's, with its novel obstacles (see _place_obstacles)
        self.planner = RoutePlanner(self.grid, paths_only=True)  # routes follow the paths
        self._free_planner = RoutePlanner(self.grid, paths_only=False)  # geodesics may cut across
        self._tour: PathTour | None = None  # made on first use: evaluation never needs it

        s = SCOUT_MINI  # the robot's description holds its speed limits; everything else reads them here
        self.v_max, self.w_max = s.v_max, s.w_max
        self.action_space = spaces.Box(np.array([-s.v_max, -s.w_max], np.float32),
                                       np.array([s.v_max, s.w_max], np.float32), dtype=np.float32)
        n = cfg.image_size
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (n, n, 3), np.uint8),
            "odom": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        })
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._sky = SkyTexture(self.model, SKY_TOP, SKY_HORIZON)
        self._lighting: str | None = None
        self._sky_dirty = False
        self._set_lighting(cfg.lighting)
        self.drive = Drive(cfg.slip, cfg.actuator_noise, cfg.odom_noise)
        self.goal: Pose | None = None
        self.route: Route | None = None
        self._goal_field: np.ndarray | None = None
        self._geo_planner = self._free_planner
        self.obstacles: list[tuple[str, Pose]] = []
        self._odom = np.zeros(3)
        self._time = 0.0
        self._steps = 0
        self._max_steps = self.config.max_steps
        self._phases = np.zeros(1 + len(self.arena.bodies.walkers))
        self._frame: np.ndarray | None = None
        #: whether reset and step render the camera; off, ``obs["rgb"]`` repeats the last frame rendered
        #: (a collection re-driving what it has written turns it off: nothing else depends on it)
        self.render_frames = True

    def _index_model(self) -> None:
        m = self.model
        jnt = {n: m.joint(f"scout_mini/{n}") for n in ("x", "y", "yaw")}
        self._qpos = np.array([int(jnt[n].qposadr[0]) for n in ("x", "y", "yaw")])
        self._qvel = np.array([int(jnt[n].dofadr[0]) for n in ("x", "y", "yaw")])
        wheels = [m.joint(f"scout_mini/{w}") for w in ("front_left", "front_right",
                                                       "rear_left", "rear_right")]
        self._wheel_dofs = np.array([int(j.dofadr[0]) for j in wheels])
        self._camera = m.camera("scout_mini/front").id
        bodies = self.arena.bodies

        def mocap(name: str) -> int:
            return int(m.body_mocapid[m.body(name).id])

        self._bus = mocap(bodies.bus) if bodies.bus else None
        self._walkers = [mocap(w) for w in bodies.walkers]
        self._pool = [(mocap(name), kind, size) for name, kind, size in bodies.obstacles]

    # -- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        opts = dict(options or {})
        unknown = sorted(set(opts) - set(RESET_OPTIONS))
        if unknown:
            raise ConfigError(f"unknown reset option {unknown[0]!r}; valid options: "
                              f"{', '.join(RESET_OPTIONS)}")
        cfg, rng = self.config, self.np_random
        self._set_lighting(opts.get("lighting", cfg.lighting))
        self.drive = Drive(float(opts.get("slip", cfg.slip)),
                           float(opts.get("actuator_noise", cfg.actuator_noise)),
                           float(opts.get("odom_noise", cfg.odom_noise)))
        mujoco.mj_resetData(self.model, self.data)

        self.route = None
        if "difficulty" in opts:
            self.route = sample_route(rng, self.planner, str(opts["difficulty"]), cfg.scale)
        start = opts.get("start")
        if start is None:
            start = self.route.start if self.route else sample_pose(
                rng, self.grid, on_path=not opts.get("start_off_path", False))
        start = self._inside(_as_pose(start, "start"), "start")
        goal = opts.get("goal", self.route.goal if self.route else None)
        goal = None if goal is None else self._inside(_as_pose(goal, "goal"), "goal")
        if goal is not None and self.route is None and "obstacles" in opts:
            self.route = self.planner.route(start, goal)
        self._place_obstacles(opts.get("obstacles", 0), rng)
        self.set_goal(goal)

        self.data.qpos[self._qpos] = start
        self._odom[:] = 0.0
        self._time, self._steps = 0.0, 0
        self._max_steps = _as_count(opts.get("max_steps", cfg.max_steps), "max_steps")
        self._phases = rng.uniform(0.0, 1.0, len(self._phases))
        self._move_mocaps(0.0)
        mujoco.mj_forward(self.model, self.data)
        obs = self._observe()
        return obs, self._info(collision=False)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                 dict[str, Any]]:
        v, w = self._check_action(action)
        rng = self.np_random
        v_wheel, w_wheel = self.drive.wheel_speeds(v, w, rng)
        forward, lateral, turn = self.drive.body_motion(v_wheel, w_wheel, rng)
        d = self.data
        d.ctrl[:] = (forward, lateral, turn)
        half_track, r = SCOUT_MINI.track / 2, SCOUT_MINI.wheel_radius
        left, right = v_wheel - w_wheel * half_track, v_wheel + w_wheel * half_track
        # the wheels spin at their own speed (for the camera); odometry reads these speeds
        d.qvel[self._wheel_dofs] = (left / r, right / r, left / r, right / r)
        self._time += self.control_dt
        self._move_mocaps(self._time)
        before = self.pose()
        collision = False
        for _ in range(self.n_substeps):
            mujoco.mj_step(self.model, d)
            # only the chassis can touch anything (contype bits), so any contact is a collision
            collision = collision or d.ncon > 0
        self._integrate_odometry(before, self.pose(), _ratio(v_wheel, forward),
                                 _ratio(w_wheel, turn), rng)
        self._steps += 1

        obs = self._observe()
        info = self._info(collision)
        if collision:
            info["collided_with"] = self._touched()
        reached = self.goal is not None and math.dist(info["pose"][:2], self.goal[:2]) \
            <= self.config.goal_radius
        if collision:
            reward = COLLISION_REWARD
        elif reached:
            reward = GOAL_REWARD
        else:
            reward = STEP_REWARD
        info["reached_goal"] = bool(reached)
        truncated = self._steps >= self._max_steps
        return obs, reward, bool(collision or reached), bool(truncated), info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._frame.copy() if self._frame is not None else self._render(self.data)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- what navigation needs beyond gymnasium -----------------------------------------------

    def render_at(self, pose: Sequence[float]) -> np.ndarray:
        """``uint8 [H, W, 3]`` from the camera placed at ``pose``; the episode is untouched."""
        probe = self._probe
        probe.qpos[:] = self.data.qpos
        probe.qpos[self._qpos] = _as_pose(pose, "pose")
        probe.mocap_pos[:] = self.data.mocap_pos
        probe.mocap_quat[:] = self.data.mocap_quat
        mujoco.mj_kinematics(self.model, probe)
        mujoco.mj_camlight(self.model, probe)
        return self._render(probe)

    @property
    def goal_radius(self) -> float:
        """m: the episode reaches its goal (reward 0, terminated) within this of the goal."""
        return self.config.goal_radius

    def set_goal(self, goal: Sequence[float] | None) -> None:
        """Set (or clear, with None) the goal whose geodesic distance ``info`` reports."""
        self.goal = None if goal is None else _as_pose(goal, "goal")
        self._goal_field = None
        if self.goal is not None:
            self._goal_field = self._geo_planner.distance_field(self.goal)

    @property
    def occupancy(self) -> OccupancyGrid:
        """This episode's occupancy: ``grid`` with the novel obstacles placed at reset blocked too."""
        return self._occupancy

    def pose(self) -> Pose:
        """Ground-truth pose (x, y, yaw) of the robot."""
        x, y, yaw = self.data.qpos[self._qpos]
        return float(x), float(y), _wrap(float(yaw))

    def geodesic_to_goal(self) -> float | None:
        if self._goal_field is None:
            return None
        return self._geo_planner.geodesic(self._goal_field, self.pose())

    # -- data collection (scaleframe.interfaces.CollectingWorld) ---------------------------------

    def behaviour_policy(self, rng: np.random.Generator) -> Any:
        """The simulated teleoperator for one whole recording, driving as ``world.behaviour``
        says (see ``behaviour.py``): with the tour, on along :meth:`path_tour` from its start."""
        from scaleframe_worlds.mujoco_scout.behaviour import RouteFollowingBehaviour

        return RouteFollowingBehaviour(self, rng, self.config.behaviour)

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state, its camera frame rendered now (after steps taken
        with ``render_frames`` off)."""
        return self._observe(render=True)

    def path_tour(self) -> PathTour:
        """The drive over every segment of the path network once each way that the behaviour
        policy drives a recording along, lap after lap; made once per world, from the layout and
        the world seed alone."""
        if self._tour is None:
            rng = np.random.default_rng([self.config.world_seed, SCENARIOS.index(self.scenario), 0x70E])
            self._tour = path_tour(path_network(self.layout), self.planner, rng,
                                   self.config.behaviour.junction_uturn)
        return self._tour

    def dataset_attrs(self) -> dict[str, Any]:
        """Root attributes of a dataset collected in this world."""
        n = self.config.image_size
        return {"scenario": self.scenario, "world_seed": self.config.world_seed,
                "scale": self.config.scale, "rate_hz": self.control_rate_hz, "image_size": [n, n],
                "camera_fov_deg": SCOUT_MINI.hfov_deg, "v_max": self.v_max, "w_max": self.w_max}

    # -- diagnostics (scaleframe.interfaces.EvaluationWorld) --------------------------------------

    def unseen_condition_frames(self, data_poses: np.ndarray, seen_lighting: list[str], count: int = 100,
                                seed: int = 0, lighting: str = "dusk", min_distance: float = 3.0
                                ) -> dict[str, np.ndarray]:
        """Frames of conditions a dataset never showed (see ``unseen.py``)."""
        from scaleframe_worlds.mujoco_scout.unseen import unseen_condition_frames

        return unseen_condition_frames(self, data_poses, seen_lighting, count, seed, lighting, min_distance)

    # -- internals -------------------------------------------------------------------------------

    def _check_action(self, action: Any) -> tuple[float, float]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):  # a caller's bug, not a user's setting
            raise ValueError(f"action {np.asarray(action).tolist()!r} is not two finite numbers; "
                             "send [v m/s, w rad/s]")
        return (float(np.clip(a[0], -self.v_max, self.v_max)),
                float(np.clip(a[1], -self.w_max, self.w_max)))

    def _integrate_odometry(self, before: Pose, after: Pose, slip_v: float, slip_w: float,
                            rng: np.random.Generator) -> None:
        """Dead-reckon one step from the wheel speeds.

        The wheels turn with the chassis' achieved motion times the slip ratio (a slipping wheel
        spins faster than the ground passes), so without slip odometry follows the truth, and
        with slip, or with the lateral push slip gives, it drifts.
        """
        dt = self.control_dt
        d_yaw = _wrap(after[2] - before[2])
        chord = math.hypot(after[0] - before[0], after[1] - before[1])
        heading = math.atan2(after[1] - before[1], after[0] - before[0])
        forward = math.cos(heading - (before[2] + d_yaw / 2))  # sign of motion along the body
        arc = chord * (d_yaw / 2 / math.sin(d_yaw / 2) if abs(d_yaw) > 1e-9 else 1.0)
        v_body, w_body = arc * forward / dt, d_yaw / dt
        half = SCOUT_MINI.track / 2
        left = v_body * slip_v - w_body * slip_w * half
        right = v_body * slip_v + w_body * slip_w * half
        if self.drive.odom_noise:
            left *= 1.0 + self.drive.odom_noise * rng.standard_normal()
            right *= 1.0 + self.drive.odom_noise * rng.standard_normal()
        v, w = (left + right) / 2, (right - left) / SCOUT_MINI.track
        mid = self._odom[2] + w * dt / 2  # midpoint rule over the step's arc
        self._odom += (v * dt * math.cos(mid), v * dt * math.sin(mid), w * dt)
        self._odom[2] = _wrap(self._odom[2])

    def _set_lighting(self, name: str) -> None:
        name = check_lighting(name)
        if name == self._lighting:
            return
        apply_lighting(self.model, name, self._sky)
        self._lighting = name
        self._sky_dirty = True

    def _render(self, data: mujoco.MjData) -> np.ndarray:
        if self._renderer is None:
            self._renderer = make_renderer(self.model, self.config.image_size)
            self._sky_dirty = False  # a new context uploads the current textures
        if self._sky_dirty:
            upload_texture(self._renderer, self.model, self._sky.id)
            self._sky_dirty = False
        return render(self._renderer, data, self._camera, self._option)

    def _observe(self, render: bool | None = None) -> dict[str, np.ndarray]:
        if self.render_frames if render is None else render:
            self._frame = self._render(self.data)
        elif self._frame is None:
            n = self.config.image_size
            self._frame = np.zeros((n, n, 3), np.uint8)
        return {"rgb": self._frame, "odom": self._odom.astype(np.float32)}

    def _info(self, collision: bool) -> dict[str, Any]:
        info: dict[str, Any] = {"pose": np.array(self.pose()), "collision": bool(collision)}
        if self._goal_field is not None:
            info["geodesic_to_goal"] = self.geodesic_to_goal()
        return info

    def _touched(self) -> str:
        """What the chassis touches now: "bus", "pedestrian", "obstacle" (a novel one) or
        "scenery" (buildings, walls, trees and benches); several joined by "+"."""
        d, m = self.data, self.model
        kinds = set()
        for k in range(d.ncon):
            for geom in (d.contact[k].geom1, d.contact[k].geom2):
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[geom])) or ""
                if name.startswith("scout_mini"):
                    continue
                leaf = name.rsplit("/", 1)[-1]
                kinds.add("bus" if leaf == "bus" else "pedestrian" if leaf.startswith("walker")
                          else "obstacle" if leaf.startswith("obstacle") else "scenery")
        return "+".join(sorted(kinds)) or "scenery"

    def _move_mocaps(self, t: float) -> None:
        d = self.data
        for mocap, xy, yaw in self._mover_poses(t):
            d.mocap_pos[mocap] = (*xy, 0.0)
            d.mocap_quat[mocap] = _yaw_quat(yaw)

    def _mover_poses(self, t: float) -> list[tuple[int, np.ndarray, float]]:
        """(mocap id, x y, yaw) of the shuttle bus and each pedestrian at episode time ``t``."""
        return [(mocap, xy[0], float(yaw[0])) for mocap, xy, yaw, _ in self._mover_paths(np.array([t]))]

    def _mover_paths(self, times: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray, tuple[float, float]]]:
        """Per moving thing: mocap id, x y ``[T, 2]`` and yaw ``[T]`` at episode ``times``, and
        its footprint's half length and half width."""
        out = []
        if self._bus is not None and self.layout.bus_loop is not None:
            xy, yaw = _along_many(self.layout.bus_loop, BUS_SPEED * times, self._phases[0], closed=True)
            out.append((self._bus, xy, yaw, (BUS_SIZE[0] / 2, BUS_SIZE[1] / 2)))
        routes = self.layout.walker_routes
        for i, mocap in enumerate(self._walkers):
            xy, yaw = _along_many(routes[i % len(routes)], WALK_SPEED * times, self._phases[1 + i], closed=False)
            out.append((mocap, xy, yaw, (WALKER_RADIUS, WALKER_RADIUS)))
        return out

    def movers(self, ahead_s: Sequence[float]) -> np.ndarray:
        """Where the moving things (shuttle bus, pedestrians) will be ``ahead_s`` seconds from now:
        ``float [T, K, 5]`` (x, y, yaw, half length, half width) of their footprints. Ground truth
        for the behaviour policy: a teleoperator sees them coming and knows the bus's loop."""
        times = self._time + np.asarray(ahead_s, dtype=np.float64)
        paths = self._mover_paths(times)
        out = np.zeros((len(times), len(paths), 5))
        for k, (_, xy, yaw, (half_l, half_w)) in enumerate(paths):
            out[:, k, :2], out[:, k, 2], out[:, k, 3], out[:, k, 4] = xy, yaw, half_l, half_w
        return out

    def _inside(self, pose: Pose, name: str) -> Pose:
        """The pose, or a ConfigError when it lies outside the scenario's ground."""
        w, h = self.layout.size
        if abs(pose[0]) > w / 2 or abs(pose[1]) > h / 2:
            raise ConfigError(f"{name} ({pose[0]:g}, {pose[1]:g}) lies outside the {self.layout.scenario} "
                              f"(x in [{-w / 2:g}, {w / 2:g}] m, y in [{-h / 2:g}, {h / 2:g}] m); give a pose "
                              "inside it (see `scaleframe world show`)")
        return pose

    def _place_obstacles(self, spec: Any, rng: np.random.Generator) -> None:
        for mocap, _, _ in self._pool:
            self.data.mocap_pos[mocap] = (0.0, 0.0, HIDDEN_Z)
        self.obstacles = []
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            if spec < 0:
                raise ConfigError(f"obstacles = {spec}: give a count of 0 or more")
            places = self._sample_obstacle_places(int(spec), rng)
        elif isinstance(spec, Sequence):
            places = [_as_pose(p[:3], "obstacles") + tuple(p[3:4]) for p in spec]
        else:
            raise ConfigError(f"obstacles = {spec!r}: give a count or a list of (x, y, yaw)")
        if len(places) > len(self._pool):
            raise ConfigError(f"{len(places)} obstacles asked, the pool holds "
                              f"{len(self._pool)}; raise world.obstacle_pool")
        free = list(self._pool)
        footprints = []
        for place in places:
            kind = place[3] if len(place) > 3 else None
            pick = next((p for p in free if kind is None or p[1] == kind), None)
            if pick is None:
                raise ConfigError(f"no free obstacle of kind {kind!r} in the pool; kinds: car, "
                                  "barrier, bin")
            free.remove(pick)
            mocap, kind, size = pick
            x, y, yaw = place[:3]
            self.data.mocap_pos[mocap] = (x, y, 0.0)
            self.data.mocap_quat[mocap] = _yaw_quat(yaw)
            self.obstacles.append((kind, (x, y, yaw)))
            footprints.append(Block(x, y, size[0], size[1], size[2], yaw).corners())
        # geodesics must go around what was placed
        self._geo_planner, self._occupancy = self._free_planner, self.grid
        if footprints:
            grid = OccupancyGrid.from_layout(self.layout, footprints)
            self._geo_planner, self._occupancy = RoutePlanner(grid, paths_only=False), grid

    def _sample_obstacle_places(self, n: int, rng: np.random.Generator) -> list[tuple]:
        """``n`` points on (or just beside) the route, away from its ends, across it."""
        if n <= 0:
            return []
        route = self.route
        if route is None:
            poses = [sample_pose(rng, self.grid, on_path=True) for _ in range(n)]
            return [p for p in poses]
        pts = route.waypoints
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        total = cum[-1]
        places = []
        for k in range(n):
            s = total * (k + rng.uniform(0.3, 0.7)) / n
            s = float(np.clip(s, min(3.0, total / 3), max(total - 2.0, total * 2 / 3)))
            i = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(seg) - 1))
            d = (pts[i + 1] - pts[i]) / max(seg[i], 1e-9)
            xy = pts[i] + d * (s - cum[i])
            side = np.array([-d[1], d[0]]) * rng.uniform(-0.8, 0.8)
            places.append((float(xy[0] + side[0]), float(xy[1] + side[1]),
                           float(math.atan2(d[1], d[0]) + math.pi / 2)))
        return places


def _as_pose(value: Any, name: str) -> Pose:
    try:
        p = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} is not a pose; give (x, y, yaw)") from None
    if len(p) == 2:
        p.append(0.0)
    if len(p) != 3 or not all(math.isfinite(v) for v in p):
        raise ConfigError(f"{name} = {value!r} is not a pose; give (x, y, yaw) as finite numbers")
    return p[0], p[1], p[2]


def _as_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{name} = {value!r}: give a whole number of control steps, 1 or more")
    return int(value)


def _ratio(wheel: float, body: float) -> float:
    """Wheel speed over body speed for one command (1 without slip)."""
    return wheel / body if abs(body) > 1e-6 else 1.0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)


def _along_many(points: np.ndarray, distance: np.ndarray, phase: float, closed: bool
                ) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``[T, 2]`` and headings ``[T]`` ``distance`` ``[T]`` m along a polyline (looping,
    or back and forth), from a start ``phase`` (share of the loop or of the way there and back)."""
    pts = np.vstack([points, points[:1]]) if closed else np.asarray(points)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return np.repeat(pts[:1], len(distance), axis=0), np.zeros(len(distance))
    if closed:
        s = (distance + phase * total) % total
        forward = np.ones(len(distance), bool)
    else:
        s = (distance + phase * 2 * total) % (2 * total)
        forward = s <= total
        s = np.where(forward, s, 2 * total - s)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = np.clip(np.searchsorted(cum, s) - 1, 0, len(seg) - 1)
    d = (pts[i + 1] - pts[i]) / np.maximum(seg[i], 1e-9)[:, None]
    xy = pts[i] + d * (s - cum[i])[:, None]
    yaw = np.arctan2(d[:, 1], d[:, 0]) + np.where(forward, 0.0, math.pi)
    return xy, yaw
