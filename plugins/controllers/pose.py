"""The ``pose`` controller: where the route's next nodes are, seen from the current frame, and
pure pursuit toward them.

A network reads a pair of latents (the current frame's, a route node's) and regresses the node's
pose in the robot's frame, ``(dx, dy, sin dyaw, cos dyaw)``: dx ahead, dy to the left. It learns
from what a robot's log has: pairs of frames of one trajectory up to ``ahead_frames`` after (or
``behind_frames`` before) each other, labelled by **wheel odometry**, never ground truth. So
that it holds up under lighting the data never showed, half the query frames are photometrically
distorted copies (gain, colour tint, gamma) encoded by the same frozen encoder; the node side is
always a clean data frame, as the map's nodes are. The field's GNM and ViNT predict relative
waypoints the same way (supervised by odometry) and follow them with a simple controller.

Driving (:meth:`PoseController.act`): every route node ahead gets an estimate each frame; with
odometry, estimates of one node are fused across frames in the odometry frame (an exponential
average, :data:`FUSE` the weight of the new one), so one bad frame does not jerk the robot. The target
is the first node at least :data:`LOOKAHEAD_M` away (the goal image after the goal node, and alone on
the final approach); pure pursuit steers ``heading_gain`` rad/s per rad of bearing, slows in bends
and turns on the spot when the target is more than :data:`TURN_IN_PLACE_RAD` off the heading (a
waypoint beside or behind the robot).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from scaleframe_plugins.controllers.obstacles import (
    PATCH,
    Camera,
    NavigationField,
    ObstacleMemory,
    ObstacleModel,
    blocked_points,
    familiar_points,
    polyline_distance,
    to_odom,
    to_robot,
    unicycle,
)
from scaleframe_plugins.nets import mlp
from scaleframe_plugins.values.ving import relative_pose
from torch import nn

from scaleframe.components import ComponentConfig
from scaleframe.interfaces import ControlInput, ControlOutput
from scaleframe.retired import RetiringSettings
from scaleframe.training.loop import stage_loop

if TYPE_CHECKING:
    from scaleframe.training.run import TrainingRun


class PoseControllerConfig(ComponentConfig, RetiringSettings):
    """Settings of the ``pose`` controller: its network and training (stage 4), and how it drives.
    How it drives (``runtime_fields``) is the run's to set; the rest is the bundle's."""

    runtime_fields: ClassVar[tuple[str, ...]] = (
        "route_nodes", "speed_m_s", "heading_gain", "fuse_frames", "avoid_obstacles", "clearance_m",
        "max_curvature", "avoid_speed_m_s", "facing_weight", "normalize_quantile", "detour_gain_m",
        "field_radius_m", "field_resolution_m", "field_margin_m", "corridor_m", "field_lookahead_m")

    latent_dim: int = Field(128, ge=1, description="D, must equal encoder.latent_dim")
    hidden: int = Field(256, ge=1)
    layers: int = Field(2, ge=1)
    steps: int = Field(4000, ge=0, description="stage-4 updates")
    batch_size: int = Field(256, ge=1)
    lr: float = Field(1e-3, gt=0, description="AdamW learning rate of stage 4")
    # training pairs: the node 1..ahead_frames frames after the query frame, or up to behind_frames
    # before it (a waypoint behind), no more than max_offset_m away by odometry
    ahead_frames: int = Field(40, ge=1)
    behind_frames: int = Field(10, ge=0)
    max_offset_m: float = Field(8.0, gt=0)
    # photometric augmentation of the query frames: the share of pairs whose query is a distorted
    # copy, the gain range (x), the tint (per channel, log-uniform within +-) and the gamma (likewise)
    augment_share: float = Field(0.5, ge=0, le=1)
    augment_gain: tuple[float, float] = (0.2, 1.3)
    augment_tint: float = Field(0.25, ge=0)
    augment_gamma: float = Field(0.3, ge=0)
    # driving
    route_nodes: int = Field(8, ge=2, description="route nodes ahead the navigator passes")
    speed_m_s: float = Field(1.0, gt=0)
    heading_gain: float = Field(1.8, gt=0, description="rad/s per rad of bearing to the target")
    fuse_frames: int = Field(10, ge=1, description="an estimate older than this many frames is replaced")
    # not driving into what it can see (scaleframe_plugins.controllers.obstacles): the data's patches
    # of the lower image (rows near_rows_from.. of the grid of 8 x 8 patches) from obstacle_frames frames (half
    # distorted as above), obstacle_reference of them kept
    avoid_obstacles: bool = True
    obstacle_frames: int = Field(6000, ge=1)
    obstacle_reference: int = Field(4000, ge=1)
    near_rows_from: int | None = Field(None, ge=0, description="first row of the patch grid checked "
                                       "(None: the lower half of the frame)")
    clearance_m: float = Field(0.45, gt=0, description="commands pass this far from blocked points")
    max_curvature: float = Field(1.5, gt=0, description="1/m, the sharpest arc tried around an obstacle")
    avoid_speed_m_s: float = Field(0.6, gt=0, description="the slower speeds of the window")
    facing_weight: float = Field(0.3, ge=0, description="m per rad of not facing the node AVOID_GOAL_M on "
                                 "at the end")
    detour_gain_m: float = Field(0.1, ge=0, description="instead of turning on the spot beside a blocked "
                                 "point, a clear command of the window that ends this much nearer the goal")
    # the way round: the cost to go to the node AVOID_GOAL_M on around the remembered blocked
    # points (NavigationField), pursued field_lookahead_m down, while blocked points lie near the
    # way ahead; else pursuit's command where it passes clear, else the clear arc nearest it, else
    # the window's command ending nearest that node, else a turn on the spot
    field_radius_m: float = Field(6.0, gt=0, description="field: half the width of its window")
    field_resolution_m: float = Field(0.2, gt=0, description="field: its cells")
    field_margin_m: float = Field(0.4, ge=0, description="field: cells this far beyond clearance_m of a "
                                  "blocked point cost four times their length (the way round keeps its distance)")
    field_lookahead_m: float = Field(1.0, gt=0, description="field: pursuit's point this far down the field")
    corridor_m: float = Field(1.5, gt=0, description="field: cells farther than this from the line of "
                              "the route's nodes (from the robot on) cost four times their length")
    # lighting unlike the data's (a frame whose mean colour is farther from the data's, as the
    # largest log ratio of a channel, than the normalize_quantile of the data's own frames are) is
    # brought to the data's colour statistics before the pose network and the obstacle check read it
    normalize_quantile: float | None = Field(0.999, gt=0, le=1, description="quantile of the data's frames "
                                             "beyond whose colour a frame is normalized (None: never)")
    # the camera's mounting (the simulated Scout mini's by default; a robot's own on a robot);
    # training sets the field of view from the dataset's (camera_fov_deg, what the world recorded)
    camera_hfov_deg: float = Field(69.0, gt=0, lt=180)
    camera_height_m: float = Field(0.4, gt=0)
    camera_forward_m: float = 0.2
    camera_pitch_deg: float = 5.0
    # |v| m/s, |w| rad/s: training sets them from the dataset's robot limits (the world's action space)
    action_limits: tuple[float, float] = (3.0, 2.52)

    #: settings an experiment retired: (their old default, what replaced them)
    retired_section: ClassVar[str] = "controller"
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        **{name: (default, "the pose controller estimates each node directly (the estimate modes chain, "
                           "track and particles are retired)")
           for name, default in (("estimate", "direct"), ("particle_count", 1024), ("particle_outlier", 0.1),
                                 ("track_gain", 0.3), ("track_gate_m", 2.0), ("track_reset_frames", 8),
                                 ("track_range_m", 5.0), ("track_near_m", 4.0), ("track_far_frames", 1),
                                 ("consensus_m", 1.0), ("facing_rad", 0.6))},
        "fuse": (0.5, "estimates of a node are fused across frames with the weight FUSE (0.5)"),
        "turn_in_place_rad": (1.2, "pursuit turns on the spot beyond TURN_IN_PLACE_RAD (1.2 rad) of bearing"),
        "avoid_planner": ("field", "the field planner finds the way round, the arcs' rule where it finds none"),
        **{name: (default, "the obstacle reference is every patch of the near rows the data saw")
           for name, default in (("obstacle_ground", "seen"), ("ground_ahead_m", 5.0),
                                 ("ground_half_width_m", 0.25))},
        "lookahead_m": (1.5, "pursuit's target is the first node at least LOOKAHEAD_M (1.5 m) away"),
        "arrive_m": (0.0, "only V says the robot arrived (ARRIVE_M, 0)"),
        "novel": (1.5, "a patch NOVEL (1.5) times the data's own kNN distance is blocked"),
        "check_s": (2.0, "commands are checked for clearance over CHECK_S (2 s)"),
        "avoid_goal_m": (4.0, "the way round leads to the first node at least AVOID_GOAL_M (4 m) away"),
        "memory_frames": (50, "blocked points are remembered for MEMORY_FRAMES (50) frames"),
        "forget_free": (True, "a remembered blocked point is always forgotten where a frame shows familiar ground"),
    }



#: ``control.avoid`` of the record: pursuit's own command, the field's, the arcs' or window's, a turn
#: on the spot with nothing clear
AVOID_NONE, AVOID_FIELD, AVOID_ARCS, AVOID_TURN = 0.0, 1.0, 2.0, 3.0
#: the weight of this frame's estimate of a node, fused with the earlier ones in the odometry frame
FUSE = 0.5
#: pursuit turns on the spot where the target's bearing is beyond this (rad)
TURN_IN_PLACE_RAD = 1.2
#: pursuit's target: the first route node at least this far (m)
LOOKAHEAD_M = 1.5
#: arrived when the goal image is estimated this near (m); 0: only V says arrived
ARRIVE_M = 0.0
#: a patch this many times the data's own kNN distance (its row's 99th percentile) is blocked
NOVEL = 1.5
#: seconds of a command checked for clearance
CHECK_S = 2.0
#: the way round (the field, the window) leads to the first route node at least this far (m)
AVOID_GOAL_M = 4.0
#: frames a blocked point is remembered (odometry frame)
MEMORY_FRAMES = 50


def augment_frames(rgb: np.ndarray, rng: np.random.Generator, config: PoseControllerConfig) -> np.ndarray:
    """Photometric copies of ``uint8 [N, H, W, 3]`` frames: gain, per-channel tint, gamma."""
    n = len(rgb)
    lo, hi = config.augment_gain
    gain = np.exp(rng.uniform(math.log(lo), math.log(hi), (n, 1, 1, 1)))
    tint = np.exp(rng.uniform(-config.augment_tint, config.augment_tint, (n, 1, 1, 3)))
    gamma = np.exp(rng.uniform(-config.augment_gamma, config.augment_gamma, (n, 1, 1, 1)))
    x = (rgb.astype(np.float32) / 255.0) ** gamma * gain * tint
    return (np.clip(x, 0.0, 1.0) * 255.0).round().astype(np.uint8)


def relative_pose_loss(pred: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """SmoothL1 on (dx, dy) in metres plus the squared error of (sin, cos) of dyaw."""
    target = torch.stack([pose[:, 0], pose[:, 1], torch.sin(pose[:, 2]), torch.cos(pose[:, 2])], -1)
    return F.smooth_l1_loss(pred[:, :2], target[:, :2]) + F.mse_loss(pred[:, 2:], target[:, 2:])


class PairSampler:
    """Pairs (query, node) of one trajectory and their odometry relative pose; ``rng`` is checkpointed."""

    def __init__(self, data: Any, config: PoseControllerConfig, seed: int) -> None:
        self.config = config
        self.rng = np.random.default_rng([seed, 4])
        self.odom = data.odom.astype(np.float64)
        lengths = np.array([t.length for t in data.trajectories])
        starts = np.array([t.start for t in data.trajectories])
        self.first = np.repeat(starts, lengths)
        self.last = np.repeat(starts + lengths - 1, lengths)

    def sample(self, n: int) -> tuple[np.ndarray, np.ndarray, torch.Tensor, np.ndarray]:
        cfg = self.config
        i = self.rng.integers(0, len(self.odom), n)
        k = self.rng.integers(-cfg.behind_frames, cfg.ahead_frames + 1, n)
        j = np.clip(i + k, self.first[i], self.last[i])
        pose = relative_pose(self.odom[i], self.odom[j])
        keep = torch.hypot(pose[:, 0], pose[:, 1]).numpy() <= cfg.max_offset_m
        augmented = self.rng.random(n) < cfg.augment_share
        return i[keep], j[keep], pose[torch.from_numpy(keep)], augmented[keep]


#: the quantiles of the data's colour distances a bundle keeps (``rgb_far``)
COLOUR_QUANTILES = (0.9, 0.99, 0.999, 1.0)


def colour_distance(means: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``[N, 3]`` frames' mean colours -> ``[N]``: the largest log ratio of a channel to ``ref``'s."""
    return np.abs(np.log((means + 1.0) / (ref + 1.0))).max(-1)


def colour_statistics(rgb: np.ndarray, chunk: int = 2048) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames ``uint8 [N, S, S, 3]`` -> the mean over frames of each frame's per-channel mean and
    spread (``float32 [3]`` each), and the ``COLOUR_QUANTILES`` of the frames' colour distance from
    that mean (:func:`colour_distance`)."""
    means, stds = [], []
    for i in range(0, len(rgb), chunk):
        x = rgb[i:i + chunk].astype(np.float32)
        means.append(x.mean(axis=(1, 2)))
        stds.append(x.std(axis=(1, 2)))
    m, s = np.concatenate(means), np.concatenate(stds)
    ref = m.mean(0)
    far = np.quantile(colour_distance(m, ref), COLOUR_QUANTILES)
    return ref.astype(np.float32), s.mean(0).astype(np.float32), far.astype(np.float32)


def _colour_defaults(module: nn.Module, state: dict[str, Any], prefix: str, *args: Any) -> None:
    """A bundle trained before the colour statistics were kept loads with none (never normalized)."""
    for name, size in (("rgb_mean", 3), ("rgb_std", 3), ("rgb_far", len(COLOUR_QUANTILES))):
        state.setdefault(prefix + name, torch.zeros(size))


def near_rows(size: int, first: int | None) -> range:
    """The rows of the patch grid of a ``size``-pixel frame that show the near ground."""
    grid = max(1, size // PATCH)
    return range(min(grid - 1, grid // 2 if first is None else first), grid)


def ground_rows(size: int) -> range:
    """The rows of the patch grid of a ``size``-pixel frame that show the ground just ahead: its
    last quarter (two rows of 8 x 8 patches of a 64 x 64 frame, the ground 0.7-1.1 m ahead)."""
    grid = max(1, size // PATCH)
    return range(grid - max(1, grid // 4), grid)


def _gaps(paths: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``[C, n, 2]`` paths, ``[P, 2]`` points -> ``[C]``: each path's nearest approach to a point
    (inf without points)."""
    if len(points) == 0:
        return np.full(len(paths), np.inf)
    d = paths.reshape(-1, 1, 2) - points[None]
    return np.sqrt((d * d).sum(-1).min(-1)).reshape(paths.shape[:2]).min(-1)


def bearing_errors(pred: torch.Tensor, pose: torch.Tensor) -> np.ndarray:
    """|bearing of the predicted (dx, dy) - true bearing| in rad."""
    d = torch.atan2(pred[:, 1], pred[:, 0]) - torch.atan2(pose[:, 1], pose[:, 0])
    return torch.remainder(d + math.pi, 2 * math.pi).sub(math.pi).abs().numpy()


class PoseController(nn.Module):
    """Relative-pose regression on latent pairs, and pure pursuit on its estimates."""

    def __init__(self, config: PoseControllerConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or PoseControllerConfig()
        self.net = mlp(2 * cfg.latent_dim, cfg.hidden, 4, cfg.layers)
        self.register_buffer("z_mean", torch.zeros(cfg.latent_dim))
        self.register_buffer("z_std", torch.ones(cfg.latent_dim))
        self.obstacles = ObstacleModel(cfg.obstacle_reference)
        # the data's colour statistics: the mean over frames of each frame's per-channel mean and
        # spread (stage 4; zeros in a bundle trained before they were kept: never normalized)
        self.register_buffer("rgb_mean", torch.zeros(3))
        self.register_buffer("rgb_std", torch.zeros(3))
        # quantiles 0.9, 0.99, 0.999, 1 of the data's frames' colour distance from rgb_mean
        self.register_buffer("rgb_far", torch.zeros(len(COLOUR_QUANTILES)))
        self._register_load_state_dict_pre_hook(_colour_defaults, with_module=True)
        self.horizon = cfg.route_nodes
        self._memory: dict[int, tuple[np.ndarray, int]] = {}
        self._blocked = ObstacleMemory(MEMORY_FRAMES)
        self._camera: Camera | None = None
        self._novelty_cache: tuple[Any, np.ndarray] | None = None  # the last frame's patch novelty
        self._turn_side = 0.0  # the way it turns on the spot while nothing ahead is clear
        self._avoided = AVOID_NONE
        self._side = 0.0  # field: the side of the line to the goal it goes round by (1 left, -1 right)
        self._t = 0
        self._pose_source: Callable[[list[int]], np.ndarray] | None = None  # oracle-pose: true target poses

    # -- the network -------------------------------------------------------------------------------

    def forward(self, z: torch.Tensor, z_node: torch.Tensor) -> torch.Tensor:
        """``[B, D], [B, D]`` -> ``[B, 4]``: the node's (dx, dy, sin dyaw, cos dyaw) in z's frame."""
        return self.net(torch.cat([(z - self.z_mean) / self.z_std, (z_node - self.z_mean) / self.z_std], -1))

    # -- driving -----------------------------------------------------------------------------------

    def reset(self) -> None:
        self._novelty_cache = None
        self._memory.clear()
        self._blocked.clear()
        self._turn_side = 0.0
        self._side = 0.0
        self._t = 0

    def use_pose_source(self, source: Callable[[list[int]], np.ndarray] | None) -> None:
        """Drive on ``source(ids) -> float [K, 3]`` (the targets' dx, dy, dyaw in the robot's frame)
        instead of the network's estimates, not fused (the ``oracle-pose`` diagnostic); None: the
        network's again."""
        self._pose_source = source

    def normalized(self, rgb: np.ndarray) -> np.ndarray | None:
        """``uint8 [S, S, 3]`` brought to the data's colour statistics (each channel's mean and
        spread), or None when its colour is as near the data's as ``normalize_quantile`` of the
        data's own frames are (or the bundle kept no statistics)."""
        q = self.config.normalize_quantile
        if q is None or float(self.rgb_std.sum()) <= 0.0:
            return None
        x = rgb.astype(np.float32)
        mean = x.mean(axis=(0, 1))
        ref_mean, ref_std = self.rgb_mean.numpy(), self.rgb_std.numpy()
        beyond = float(np.interp(q, COLOUR_QUANTILES, self.rgb_far.numpy()))
        if float(colour_distance(mean[None], ref_mean)[0]) <= beyond:
            return None
        std = x.std(axis=(0, 1)) + 1.0
        return np.clip((x - mean) / std * ref_std + ref_mean, 0, 255).astype(np.uint8)

    @torch.no_grad()
    def ground_novelty(self, rgb: np.ndarray) -> float:
        """``uint8 [S, S, 3]`` -> how unlike the ground the data drove on the ground just ahead is:
        the patch novelty of its most familiar patch among :func:`ground_rows` (the grid's last
        quarter, the nearest ground) against the data's own patches (the obstacle model; the frame
        brought to the data's colours where its lighting is unlike theirs). A robot on a path the
        logs drove has some of it right before it; off the paths every patch there is lawn the
        logs never drove over (``navigation.lost_ground_quantile``, ``scaleframe diagnose``'s
        ``lost_ground_auroc``)."""
        normalized = self.normalized(rgb)
        frame = rgb if normalized is None else normalized
        rows, near = ground_rows(rgb.shape[0]), near_rows(rgb.shape[0], self.config.near_rows_from)
        # both end at the grid's last row: where the obstacle check reads these rows too, its novelty is kept
        novelty = self.patch_novelty(frame, near)[rows.start - near.start:] if near.start <= rows.start else \
            self.obstacles.novelty(frame, rows)
        return float(novelty.min())

    def patch_novelty(self, rgb: np.ndarray, rows: range) -> np.ndarray:
        """The obstacle model's patch novelty of frame ``rgb`` in ``rows``, kept for the step's frame
        (the navigator's ground gate and then the controller's obstacle check read it)."""
        model = self.obstacles  # a model refitted or loaded since is another model
        key = (id(model), model.reference._version, self._t, rows.start, rows.stop, rgb.shape, rgb.tobytes())
        if self._novelty_cache is None or self._novelty_cache[0] != key:
            self._novelty_cache = (key, self.obstacles.novelty(rgb, rows))
        return self._novelty_cache[1]

    @torch.no_grad()
    def act(self, step: ControlInput) -> ControlOutput:
        cfg = self.config
        rgb = self.normalized(step.rgb)
        if rgb is not None:  # unfamiliar lighting: the network and the obstacle check read the normalized frame
            step = dataclasses.replace(step, rgb=rgb, z=step.model.encode(rgb[None])[0])
        targets, ids = step.ahead, [int(i) for i in step.ahead_ids]
        if not step.final and step.goal_latent is not None and step.at_goal_node(len(ids) - 1):
            targets, ids = torch.cat([targets, step.goal_latent[None]]), ids + [-1]  # then the goal image
        if self._pose_source is not None:  # oracle-pose: the truth, not fused
            xy = np.asarray(self._pose_source(ids), np.float64)[:, :2]
        else:
            pred = self(step.z[None].expand(len(targets), -1), targets).double()
            xy = pred[:, :2].numpy()
            if step.odom is not None:
                xy = self._fused(xy, ids, step.odom)
        self._t += 1
        dist = np.hypot(xy[:, 0], xy[:, 1])
        if step.final:
            k = 0
        else:
            k = next((i for i in range(1, len(xy)) if dist[i] >= LOOKAHEAD_M), len(xy) - 1)
        to_end = float(dist[-1]) if ids[-1] == -1 or step.final else math.inf
        v, w = self._pursue(float(xy[k, 0]), float(xy[k, 1]), to_end)
        info = {"target_dx": round(float(xy[k, 0]), 3), "target_dy": round(float(xy[k, 1]), 3),
                "normalized": float(rgb is not None)}
        if cfg.avoid_obstacles:
            far = next((i for i in range(k, len(xy)) if dist[i] >= AVOID_GOAL_M), len(xy) - 1)
            v, w, info["blocked_points"] = self._avoid(step.rgb, step.odom, v, w, xy[far], xy[k:far + 1])
            info["avoid"] = self._avoided
        # the goal image is here by this estimate: on the final approach, or the route's end in sight
        at_goal = (step.final or ids[-1] == -1) and float(dist[-1]) <= ARRIVE_M
        return ControlOutput(np.array([v, w], np.float32), min(k, len(step.ahead) - 1), info, at_goal)

    def _fused(self, xy: np.ndarray, ids: list[int], odom: tuple[float, float, float]) -> np.ndarray:
        """Each node's estimate averaged over frames in the odometry frame, back in the robot's."""
        cfg = self.config
        world = to_odom(xy, odom)
        for n, node in enumerate(ids):
            old = self._memory.get(node)
            if old is not None and self._t - old[1] <= cfg.fuse_frames:
                world[n] = (1.0 - FUSE) * old[0] + FUSE * world[n]
            self._memory[node] = (world[n].copy(), self._t)
        return to_robot(world, odom)

    @torch.no_grad()
    def cleared(self, rgb: np.ndarray, odom: tuple[float, float, float] | None, action: np.ndarray) -> np.ndarray:
        """Recovery's command ``action`` (v, w) through the obstacle check the route's commands
        pass (:class:`scaleframe.interfaces.ClearsCommands`): this frame's blocked points and those
        remembered; the command where its next seconds pass clear, else the field's or the nearest
        clear command toward where it led in :data:`CHECK_S`, else a turn on the spot."""
        if not self.config.avoid_obstacles:
            return np.asarray(action, np.float32)
        normalized = self.normalized(rgb)
        frame = rgb if normalized is None else normalized
        v, w = float(action[0]), float(action[1])
        ends, _ = unicycle(np.array([[max(v, 0.3), w]]), CHECK_S, 10)
        v, w, _ = self._avoid(frame, odom, v, w, ends[0, -1])
        self._t += 1
        return np.array([v, w], np.float32)

    def _avoid(self, rgb: np.ndarray, odom: tuple[float, float, float] | None, v: float, w: float, goal: np.ndarray,
               route: np.ndarray | None = None) -> tuple[float, float, float]:
        """Pursuit's command ``(v, w)``, or the way round what the frame shows blocked (and what
        was): the ``field`` planner's toward ``goal`` (a node a few metres on, robot frame; ``route``
        the nodes up to it), else the ``arcs`` logic's, else a turn on the spot (see the module
        :mod:`scaleframe_plugins.controllers.obstacles`). Returns (v, w, how many blocked points a
        checked command could reach)."""
        cfg = self.config
        size = int(rgb.shape[0])
        if self._camera is None or self._camera.size != size:
            self._camera = Camera(size, cfg.camera_hfov_deg, cfg.camera_height_m, cfg.camera_forward_m,
                                  cfg.camera_pitch_deg)
        rows = near_rows(size, cfg.near_rows_from)
        novelty = self.patch_novelty(rgb, rows)
        # familiar ground can only forget what is remembered
        free = familiar_points(novelty, rows, self._camera, NOVEL, cfg.field_radius_m) if self._blocked.points else None
        remembered = self._blocked.update(self._t, blocked_points(novelty, rows, self._camera, NOVEL), odom, free)
        # only points a checked command can come within clearance_m of matter, each once (a robot
        # standing still remembers the same points every frame)
        reach = CHECK_S * max(v, cfg.avoid_speed_m_s) + cfg.clearance_m
        points = np.unique(remembered[np.hypot(remembered[:, 0], remembered[:, 1]) <= reach + 1e-9], axis=0)
        count = float(len(points))
        command = self._field_command(remembered, points, goal, route)
        self._avoided = AVOID_FIELD if command is not None and command != (v, w) else AVOID_NONE
        if command is None:
            command = self._clear_command(points, v, w, goal)
            self._avoided = AVOID_NONE if command == (v, w) else AVOID_ARCS
        if command is not None:
            self._turn_side = 0.0
            return command[0], command[1], count
        # nothing clear: turn on the spot, the way it turned last (else to the freer side of the frame)
        if self._turn_side == 0.0:
            free = (novelty <= NOVEL).all(axis=0)  # columns with nothing novel, the image's left first
            half = len(free) // 2
            self._turn_side = 1.0 if free[:half].sum() >= free[half:].sum() else -1.0  # image left: robot's left
        self._avoided = AVOID_TURN
        return 0.0, self._turn_side * min(cfg.action_limits[1], cfg.heading_gain), count

    def _field_command(self, remembered: np.ndarray, points: np.ndarray, goal: np.ndarray,
                       route: np.ndarray | None = None) -> tuple[float, float] | None:
        """The ``field`` planner: the cost to go to ``goal`` (robot frame) round the remembered
        blocked points, off ``route``'s corridor costing more; pursuit of the point
        ``field_lookahead_m`` down it (slower near a blocked point) where that command passes
        clear, else the clear command of the window (two slower speeds, eleven turn rates) that
        ends lowest on it. None (the ``arcs`` logic then decides) where no remembered blocked point
        lies within ``clearance_m + field_margin_m`` of the way ahead (the line through ``route``, the
        nodes from pursuit's target to ``goal``), or where no command is clear."""
        cfg = self.config
        r = cfg.field_radius_m
        near = remembered[(np.abs(remembered) < r).all(-1)]
        if len(near) == 0:
            self._side = 0.0
            return None
        line = np.vstack([np.zeros((1, 2)), goal[None] if route is None else route])
        if float(polyline_distance(near, line).min()) > cfg.clearance_m + cfg.field_margin_m:
            return None  # nothing near the way ahead: pursuit drives (the arcs still check it)
        field = NavigationField(np.unique(np.round(near, 2), axis=0), goal, r, cfg.field_resolution_m,
                                cfg.clearance_m, cfg.field_margin_m, route=line, corridor_m=cfg.corridor_m,
                                side=self._side)
        # pursuit of the point field_lookahead_m down the field (slower within field_margin_m of a
        # blocked point) when it passes clear; else the window's clear command that leads lowest
        nearest = float(np.hypot(points[:, 0], points[:, 1]).min()) if len(points) else math.inf
        need = min(cfg.clearance_m, nearest)  # a robot already nearer a point must not get nearer still
        target = field.descend(cfg.field_lookahead_m)
        if target is not None:
            across = float(goal[0] * target[1] - goal[1] * target[0]) / max(float(np.hypot(*goal)), 1e-9)
            if abs(across) > 2 * cfg.field_resolution_m:
                self._side = math.copysign(1.0, across)  # the side of the line to the goal it goes round by
        w_max = cfg.action_limits[1]
        if target is not None and float(np.hypot(*target)) > 1e-6:
            pv, pw = self._pursue(float(target[0]), float(target[1]), math.inf)
            gap = float(_gaps(unicycle(np.array([[pv, pw]]), CHECK_S, 10)[0], points)[0])
            if pv <= 0.0 or gap >= need:
                return (min(pv, cfg.avoid_speed_m_s) if gap < cfg.clearance_m + cfg.field_margin_m else pv), pw
        commands, paths, _ = self._window_commands()
        clear = _gaps(paths, points) >= need
        score = np.where(clear, field.at(paths[:, -1]), np.inf)
        if not np.isfinite(score).any():
            return None
        pick = int(np.argmin(score))
        return float(commands[pick, 0]), float(np.clip(commands[pick, 1], -w_max, w_max))

    def _clear_command(self, points: np.ndarray, v: float, w: float, goal: np.ndarray) -> tuple[float, float] | None:
        """Pursuit's command (v, w) when nothing is in the way or its check passes clear; else the
        clear arc nearest it, a little slower; else the window's clear command; None when nothing
        is clear. Pursuit's turn on the spot (``v <= 0``) is kept unless blocked points are near and
        a clear command of the window gets nearer ``goal``: turning to face a node behind an
        obstacle would face the obstacle again, and the obstacle check turn the robot away again."""
        cfg = self.config
        if len(points) == 0:
            return v, w
        if v <= 0.0:
            window = self._window(points, goal)
            if window is not None and window[2] < float(np.hypot(*goal)) - cfg.detour_gain_m:
                return window[0], window[1]
            return v, w
        # the arc nearest pursuit's whose first CHECK_S * v metres are clear, a little slower
        curvatures = np.concatenate([[w / v], np.linspace(-cfg.max_curvature, cfg.max_curvature, 15)])
        speed = min(v, cfg.avoid_speed_m_s)
        arcs, _ = unicycle(np.stack([np.full_like(curvatures, speed), speed * curvatures], -1),
                           CHECK_S * v / speed, 10)
        clear = _gaps(arcs, points) >= cfg.clearance_m
        if clear[0]:
            return v, w
        if clear.any():
            pick = int(np.argmin(np.where(clear, np.abs(curvatures - w / v), np.inf)))
            return speed, float(np.clip(speed * curvatures[pick], -cfg.action_limits[1], cfg.action_limits[1]))
        # no clear arc: the clear command of the dynamic window that ends nearest the goal, facing it
        window = self._window(points, goal)
        return None if window is None else (window[0], window[1])

    def _window_commands(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The small dynamic window: ``[C, 2]`` commands (two slower speeds x eleven turn rates),
        where their next :data:`CHECK_S` seconds take the robot ``[C, n, 2]`` and its heading then ``[C]``."""
        cfg = self.config
        turns = np.linspace(-1.0, 1.0, 11) * min(cfg.action_limits[1], cfg.heading_gain)
        speeds = np.array([cfg.avoid_speed_m_s / 2, cfg.avoid_speed_m_s])
        commands = np.array([[a, b] for a in speeds for b in turns])
        paths, heading = unicycle(commands, CHECK_S, 10)
        return commands, paths, heading

    def _window(self, points: np.ndarray, goal: np.ndarray) -> tuple[float, float, float] | None:
        """The clear command of a small dynamic window (two slower speeds x eleven turn rates) that
        ends nearest ``goal`` (robot frame) and faces it: (v, w, its end's distance to the goal),
        or None when none is clear."""
        cfg = self.config
        w_max = cfg.action_limits[1]
        commands, paths, heading = self._window_commands()
        clear = _gaps(paths, points) >= cfg.clearance_m
        if not clear.any():
            return None
        end = paths[:, -1]
        to_goal = np.hypot(*(goal[None] - end).T)
        facing = np.abs(np.remainder(np.arctan2(goal[1] - end[:, 1], goal[0] - end[:, 0]) - heading + math.pi,
                                     2 * math.pi) - math.pi)
        pick = int(np.argmin(np.where(clear, to_goal + cfg.facing_weight * facing, np.inf)))
        return float(commands[pick, 0]), float(np.clip(commands[pick, 1], -w_max, w_max)), float(to_goal[pick])

    def _pursue(self, dx: float, dy: float, to_end_m: float) -> tuple[float, float]:
        cfg = self.config
        bearing = math.atan2(dy, dx)
        w = cfg.heading_gain * bearing
        v = cfg.speed_m_s * max(0.0, math.cos(bearing)) if abs(bearing) < TURN_IN_PLACE_RAD else 0.0
        v = min(v, 0.3 + to_end_m)
        v_max, w_max = cfg.action_limits
        return float(np.clip(v, -v_max, v_max)), float(np.clip(w, -w_max, w_max))

    # -- training (stage 4) ----------------------------------------------------------------------

    def train_stage(self, stage: int, run: TrainingRun) -> dict[str, float] | None:
        """Stage 4: regress odometry relative poses of frame pairs, half the queries distorted."""
        if stage != 4:
            return None
        from scaleframe.training.stage3 import latents_of

        cfg = self.config
        data = run.train_data
        encoder = run.components["encoder"]
        began = time.perf_counter()
        rng = np.random.default_rng([run.config.core.seed, 41])
        z = latents_of(encoder, data.rgb)
        z_aug = self._augmented_latents(encoder, data.rgb, rng)
        for name, value in zip(("rgb_mean", "rgb_std", "rgb_far"), colour_statistics(data.rgb), strict=True):
            getattr(self, name).copy_(torch.from_numpy(value))
        self.z_mean.copy_(z.mean(0))
        self.z_std.copy_(z.std(0).clamp(min=1e-6))
        encoded_s = time.perf_counter() - began
        sampler = PairSampler(data, cfg, run.config.core.seed)

        def loss(step: int) -> tuple[torch.Tensor, dict[str, float]]:
            i, j, pose, augmented = sampler.sample(cfg.batch_size)
            query = torch.where(torch.from_numpy(augmented)[:, None], z_aug[i], z[i])
            value = relative_pose_loss(self(query, z[j]), pose)
            return value, {"pose": value.item()}

        metrics = stage_loop(run, 4, cfg.steps, {"controller": self}, self.parameters(), loss, run.generator(4),
                             sampler=sampler, lr=cfg.lr)
        metrics["stage4_encode_s"] = encoded_s
        # the obstacle model is fitted whether or not avoid_obstacles is on: the switch is the run's
        frames = rng.permutation(len(data.rgb))[:cfg.obstacle_frames]
        rgb = data.rgb[np.sort(frames)]
        distort = rng.random(len(rgb)) < cfg.augment_share
        rgb[distort] = augment_frames(rgb[distort], rng, cfg)
        rows = near_rows(rgb.shape[1], cfg.near_rows_from)
        metrics.update(self.obstacles.fit(rgb, rows, rng))
        if run.heldout_data is not None:
            metrics.update(self.heldout_metrics(encoder, run.heldout_data, run.config.core.seed))
        return metrics

    def _augmented_latents(self, encoder: Any, rgb: np.ndarray, rng: np.random.Generator,
                           chunk: int = 2048) -> torch.Tensor:
        from scaleframe.training.stage3 import latents_of

        return torch.cat([latents_of(encoder, augment_frames(rgb[i:i + chunk], rng, self.config))
                          for i in range(0, len(rgb), chunk)])

    @torch.no_grad()
    def heldout_metrics(self, encoder: Any, data: Any, seed: int, pairs: int = 4000) -> dict[str, float]:
        """Bearing errors (rad) to held-out nodes over 1 m away, clean and distorted queries."""
        from scaleframe.training.stage3 import latents_of

        self.eval()
        rng = np.random.default_rng([seed, 42])
        z = latents_of(encoder, data.rgb)
        z_aug = self._augmented_latents(encoder, data.rgb, rng)
        sampler = PairSampler(data, self.config.model_copy(update={"behind_frames": 0}), seed + 1)
        i, j, pose, _ = sampler.sample(pairs)
        far = torch.hypot(pose[:, 0], pose[:, 1]).numpy() > 1.0
        out = {}
        for name, query in (("", z), ("_distorted", z_aug)):
            err = bearing_errors(self(query[i], z[j]), pose)[far]
            out[f"stage4_heldout_bearing_median{name}"] = float(np.median(err)) if len(err) else float("nan")
            out[f"stage4_heldout_bearing_p90{name}"] = float(np.quantile(err, 0.9)) if len(err) else float("nan")
        return out
