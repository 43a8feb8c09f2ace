"""The scene of one trial as meshcat commands: the world, the map, and what changes each step.

:class:`RunScene` turns a trial into three lists of packed meshcat commands (msgpack bytes, exactly
what meshcat's viewer decodes):

- ``static_commands``: background, the world's geometry, the topological map, start and goal;
- ``reset_commands``: the robot and the empty per-step layers (sent again before a replay seeks back);
- ``frame_commands(view)`` per step: the robot's pose and colour, its trail, the moving bodies, the
  route, the localized node and, while recovering, the imagined subgoals of the chosen plan and the
  best candidates. A frame only sends what changed since the previous one, so frames are applied
  in order from a reset (the page does that when it seeks).

Marker colours are saturated hues that the scenarios never use (their materials are muted), and
markers are unlit, so a pixel's colour alone says what it shows; the browser test relies on that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import umsgpack
from meshcat import geometry as mg
from meshcat.commands import Delete, SetObject, SetProperty, SetTransform
from meshcat.path import Path

from scaleframe.viz.world_geometry import Mesh, WorldGeometry, box_mesh, ellipsoid_mesh


class Palette:
    """Marker colours (0xRRGGBB). Unlit, so they reach the screen unchanged."""

    ROBOT = 0xFF00FF  # magenta: localized and navigating
    ROBOT_LOST = 0xFF0000  # red: lost, carrying on from the best node (no recovery)
    ROBOT_RECOVER = 0xFF8000  # orange: lost and recovering (Algorithm 2)
    MAP_NODE = 0x00FFFF  # cyan
    MAP_EDGE = 0x0A8A8A
    ROUTE = 0x0040FF  # saturated blue
    LOCALIZED = 0x00FF00  # green: the node the robot is localized at
    GOAL = 0xFFD700
    PLAN = 0xFFFF00  # yellow: the chosen plan's imagined subgoals
    CANDIDATE = 0xFFB000
    NOVEL = 0xFFFFFF  # an imagined subgoal that looks like no map node
    HEADING = 0xFFFFFF


VARIANTS = {"navigate": Palette.ROBOT, "lost": Palette.ROBOT_LOST, "recover": Palette.ROBOT_RECOVER}
BACKGROUND_TOP, BACKGROUND_BOTTOM = [214, 229, 242], [246, 246, 242]
NODE_Z, ROUTE_Z, TRAIL_Z, PLAN_Z = 0.45, 0.16, 0.1, 0.8
TRAIL_CHUNK = 10  # steps per trail object: one small object re-sent a step, not one object per step
SCOUT_SIZE = (0.61, 0.58, 0.24)  # the robot's box (m), from the world's README
GOAL_KNOB_M = 0.6  # diameter of the ball on top of the goal's pole
#: an imagined subgoal farther than this many times the map's typical nearest-neighbour latent
#: distance from every node is not localized on the map but drawn as novel, ahead of the robot
NOVEL_FACTOR = 3.0


def rgb01(colour: int) -> np.ndarray:
    return np.array([(colour >> 16) & 255, (colour >> 8) & 255, colour & 255], np.float32) / 255.0


def hex_colour(rgba: Sequence[float]) -> int:
    r, g, b = (int(round(min(max(c, 0.0), 1.0) * 255)) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


# -- packed commands -------------------------------------------------------------------------------------


def _path(path: str) -> Path:
    return Path(tuple(p for p in path.split("/") if p))


def pack(command: Any) -> bytes:
    return umsgpack.packb(command.lower())


def set_mesh(path: str, mesh: Mesh, colour: int, *, lit: bool = False, opacity: float = 1.0,
             vertex_colours: np.ndarray | None = None) -> bytes:
    vertices, faces = mesh
    material_type = mg.MeshLambertMaterial if lit else mg.MeshBasicMaterial
    material = material_type(color=colour, opacity=opacity, vertexColors=vertex_colours is not None,
                             reflectivity=0.2)
    geometry = mg.TriangularMeshGeometry(vertices, faces, color=vertex_colours)
    return pack(SetObject(geometry, material, _path(path)))


def set_lines(path: str, segments: np.ndarray, colour: int) -> bytes:
    """``segments`` float [S, 2, 3]: S line segments, drawn one pixel wide."""
    points = np.asarray(segments, np.float32).reshape(-1, 3).T
    obj = mg.LineSegments(mg.PointsGeometry(points), mg.LineBasicMaterial(color=colour))
    return pack(SetObject(obj, path=_path(path)))


def set_matrix(path: str, matrix: np.ndarray) -> bytes:
    return pack(SetTransform(np.asarray(matrix, np.float64), _path(path)))


def set_visible(path: str, visible: bool) -> bytes:
    return pack(SetProperty("visible", bool(visible), _path(path)))


def set_property(path: str, key: str, value: Any) -> bytes:
    return pack(SetProperty(key, value, _path(path)))


def delete(path: str) -> bytes:
    return pack(Delete(_path(path)))


def pose_matrix(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], np.float64)


# -- marker shapes ----------------------------------------------------------------------------------------


def spheres(centres: np.ndarray, radius: float, detail: int = 8) -> Mesh:
    """One mesh of low-poly spheres at ``centres`` [N, 3] (one draw call for a whole map);
    ``detail`` 4 makes octahedra (6 vertices each), small enough for maps of thousands of nodes."""
    v, f = ellipsoid_mesh(np.full(3, radius), n_lon=detail, n_lat=max(1, detail // 2 - 1) if detail <= 4 else 4)
    centres = np.asarray(centres, np.float32).reshape(-1, 3)
    n = len(centres)
    vertices = (v[None] + centres[:, None]).reshape(-1, 3)
    faces = (f[None] + (np.arange(n) * len(v))[:, None, None]).reshape(-1, 3)
    return vertices.astype(np.float32), faces.astype(np.uint32)


def strip(points: np.ndarray, width: float, z: float) -> Mesh:
    """A flat band along the polyline ``points`` [N, 2], one quad a segment (WebGL lines are one pixel wide)."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    a, b = pts[:-1], pts[1:]
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 1e-6
    a, b, d, length = a[keep], b[keep], d[keep], length[keep]
    if not len(a):
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    u = d / length[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], 1) * (width / 2)
    a, b = a - u * (width / 2), b + u * (width / 2)  # overlap at the joints
    quad = np.stack([a - n, a + n, b + n, b - n], 1)  # [S, 4, 2]
    v = np.concatenate([quad, np.full((*quad.shape[:2], 1), z)], -1).reshape(-1, 3)
    base = 4 * np.arange(len(quad))[:, None, None]
    f = (np.array([[0, 1, 2], [0, 2, 3]])[None] + base).reshape(-1, 3)
    return v.astype(np.float32), f.astype(np.uint32)


def robot_mesh() -> Mesh:
    """The Scout mini's box, drawn 1.5 times its size so it stays visible from afar."""
    sx, sy, sz = (1.5 * s for s in SCOUT_SIZE)
    v, f = box_mesh(np.array([sx / 2, sy / 2, sz / 2]))
    return v + np.array([0, 0, sz / 2], np.float32), f


def heading_mesh() -> Mesh:
    """A flat arrow on the robot's roof, pointing along +x (its heading)."""
    h = 1.5 * SCOUT_SIZE[2] + 0.02
    v = np.array([[0.55, 0, h], [-0.25, 0.3, h], [-0.1, 0, h], [-0.25, -0.3, h]], np.float32)
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


def ring_mesh(inner: float, outer: float, z: float, n: int = 32) -> Mesh:
    a = np.arange(n) * 2 * math.pi / n
    c, s = np.cos(a), np.sin(a)
    v = np.vstack([np.c_[inner * c, inner * s, np.full(n, z)], np.c_[outer * c, outer * s, np.full(n, z)]])
    i, j = np.arange(n), (np.arange(n) + 1) % n
    f = np.vstack([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    return v.astype(np.float32), f.astype(np.uint32)


def disc_mesh(radius: float, z: float, n: int = 32) -> Mesh:
    a = np.arange(n) * 2 * math.pi / n
    v = np.vstack([[[0, 0, z]], np.c_[radius * np.cos(a), radius * np.sin(a), np.full(n, z)]]).astype(np.float32)
    f = np.stack([np.zeros(n), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n], 1).astype(np.uint32)
    return v, f


# -- what one step shows ----------------------------------------------------------------------------------


@dataclass
class PlanView:
    """The chosen recovery plan as drawn: where its imagined subgoals localize on the map."""

    cost: float
    terms: dict[str, float]
    subgoal_nodes: list[int | None]  # per subgoal z_1..z_K: a map node, or None when novel
    candidate_nodes: list[int] = field(default_factory=list)  # final subgoals of the best candidates
    candidates: int = 0  # how many plans were weighed


@dataclass
class StepView:
    """One control step as the visualizer shows it (from a StepEvent, or a run.json record)."""

    t: int
    time_s: float
    pose: tuple[float, float, float] | None
    mode: str  # "navigate", "recover" or "arrived"
    node: int | None  # the localized node, None when lost
    lost: bool
    route: tuple[int, ...] = ()
    action: tuple[float, float] = (0.0, 0.0)
    value: float | None = None
    geodesic: float | None = None
    plan: PlanView | None = None
    rgb: np.ndarray | None = None  # uint8 [H, W, 3], the camera frame

    @property
    def variant(self) -> str:
        """Which robot colour: recovering, lost without recovery, or localized."""
        if self.mode == "recover":
            return "recover"
        return "lost" if self.lost else "navigate"


class SubgoalLocator:
    """Where an imagined latent lies on the map: its nearest node in latent space, or novel.

    The planner's subgoals are latents, not places. The nearest map latent (L2) is the place they
    resemble; one farther than ``NOVEL_FACTOR`` times the map's typical nearest-neighbour distance
    resembles nothing mapped, and is drawn as novel instead of at a misleading node.
    """

    def __init__(self, latents: torch.Tensor | np.ndarray, novel_factor: float = NOVEL_FACTOR) -> None:
        # numpy, not torch: these are a handful of small products per step, where torch's dispatch
        # and thread start-up cost more than the arithmetic
        self.latents = np.ascontiguousarray(np.asarray(latents, np.float32))
        self.sq_norms = (self.latents.astype(np.float64) ** 2).sum(1)
        rng = np.random.default_rng(0)
        sample = self.latents[rng.permutation(len(self.latents))[:2000]]
        d = self._sq_distances(sample)
        d[d <= 1e-12] = np.inf  # a node is not its own neighbour
        nn = np.sqrt(d.min(1))
        nn = nn[np.isfinite(nn)]
        self.novel_distance = float(novel_factor * np.quantile(nn, 0.9)) if len(nn) else float("inf")

    def _sq_distances(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, np.float32)
        return np.maximum((z.astype(np.float64) ** 2).sum(1)[:, None] + self.sq_norms[None]
                          - 2.0 * (z @ self.latents.T).astype(np.float64), 0.0)

    def locate(self, z: np.ndarray | torch.Tensor) -> list[int | None]:
        z = np.asarray(z, np.float32).reshape(-1, self.latents.shape[1])
        d = self._sq_distances(z)
        best = d.argmin(1)
        dist = np.sqrt(d[np.arange(len(z)), best])
        return [int(i) if float(v) <= self.novel_distance else None for v, i in zip(dist, best, strict=True)]


#: more edges than this are thinned to the strongest per node: a dense map drawn whole is a grey mat
MAX_DRAWN_EDGES = 6000


def drawn_edges(edges: np.ndarray, weights: np.ndarray | None, num_nodes: int) -> np.ndarray:
    """Edges to draw: each undirected pair once; past ``MAX_DRAWN_EDGES``, each node's cheapest few."""
    if not len(edges):
        return edges
    pairs = np.sort(edges, 1)
    w = np.zeros(len(edges)) if weights is None or len(weights) != len(edges) else np.asarray(weights, np.float64)
    order = np.lexsort((w, pairs[:, 1], pairs[:, 0]))
    pairs, w = pairs[order], w[order]
    first = np.r_[True, np.any(pairs[1:] != pairs[:-1], 1)]
    pairs, w = pairs[first], w[first]
    pairs, w = pairs[pairs[:, 0] != pairs[:, 1]], w[pairs[:, 0] != pairs[:, 1]]
    if len(pairs) <= MAX_DRAWN_EDGES:
        return pairs
    per_node = max(1, MAX_DRAWN_EDGES // max(num_nodes, 1))
    by_weight = np.argsort(w, kind="stable")
    count = np.zeros(num_nodes, np.int64)
    keep = []
    for i in by_weight:
        a, b = pairs[i]
        if count[a] < per_node or count[b] < per_node:
            keep.append(i)
            count[a] += 1
            count[b] += 1
        if len(keep) >= MAX_DRAWN_EDGES:
            break
    return pairs[np.sort(np.asarray(keep, np.int64))]


class RunScene:
    """Builds the commands of one trial; keeps what it last sent so that frames carry only changes."""

    def __init__(self, geometry: WorldGeometry | None, node_poses: np.ndarray | None,
                 edges: np.ndarray | None, goal_pose: Sequence[float] | None = None,
                 start_pose: Sequence[float] | None = None, weights: np.ndarray | None = None) -> None:
        self.geometry = geometry
        self.nodes = None if node_poses is None else np.asarray(node_poses, np.float64)[:, :3]
        self.edges = np.zeros((0, 2), np.int64) if edges is None else np.asarray(edges, np.int64).reshape(-1, 2)
        self.weights = weights
        self.goal_pose, self.start_pose = goal_pose, start_pose
        self._reset_state()

    def _reset_state(self) -> None:
        self._variant: str | None = None
        self._route: tuple[int, ...] | None = None
        self._hops: set[tuple[int, int]] = set()
        self._node: int | None = -1
        self._plan_drawn = False
        self._moving: dict[int, tuple[bool, np.ndarray]] = {}
        self._trail: list[tuple[np.ndarray, str]] = []
        self._pose: tuple[float, float, float] | None = None

    # -- once per trial ---------------------------------------------------------------------------

    def static_commands(self) -> list[bytes]:
        cmds = [set_property("/Background", "top_color", BACKGROUND_TOP),
                set_property("/Background", "bottom_color", BACKGROUND_BOTTOM),
                set_visible("/Grid", False), set_visible("/Axes", False)]
        if self.geometry is not None:
            for i, m in enumerate(self.geometry.static):
                cmds.append(set_mesh(f"/world/static/{i}", (m.vertices, m.faces), hex_colour(m.rgba), lit=True,
                                     opacity=float(m.rgba[3])))
            for body in self.geometry.moving:
                for i, m in enumerate(body.meshes):
                    cmds.append(set_mesh(f"/world/moving/{body.name}/{i}", (m.vertices, m.faces),
                                         hex_colour(m.rgba), lit=True, opacity=float(m.rgba[3])))
        if self.nodes is not None and len(self.nodes):
            centres = np.c_[self.nodes[:, :2], np.full(len(self.nodes), NODE_Z)]
            detail = 8 if len(centres) <= 500 else 4
            cmds.append(set_mesh("/map/nodes", spheres(centres, 0.25, detail), Palette.MAP_NODE))
            edges = drawn_edges(self.edges, self.weights, len(centres))
            if len(edges):
                seg = np.stack([centres[edges[:, 0]], centres[edges[:, 1]]], 1)
                cmds.append(set_lines("/map/edges", seg, Palette.MAP_EDGE))
        if self.goal_pose is not None:
            gx, gy = float(self.goal_pose[0]), float(self.goal_pose[1])
            cmds.append(set_mesh("/markers/goal/area", disc_mesh(1.0, 0.03), Palette.GOAL, opacity=0.6))
            cmds.append(set_mesh("/markers/goal/pole", box_mesh(np.array([0.08, 0.08, 1.5])), Palette.GOAL))
            cmds.append(set_matrix("/markers/goal/pole", pose_matrix(0, 0, 0, 1.5)))
            # a solid knob on the pole: what the goal looks like from above (the area is translucent)
            cmds.append(set_mesh("/markers/goal/knob", spheres(np.array([[0.0, 0.0, 3.0]]), GOAL_KNOB_M / 2),
                                 Palette.GOAL))
            cmds.append(set_matrix("/markers/goal", pose_matrix(gx, gy)))
        if self.start_pose is not None:
            cmds.append(set_mesh("/markers/start", disc_mesh(0.6, 0.03), 0xFFFFFF, opacity=0.7))
            cmds.append(set_matrix("/markers/start", pose_matrix(float(self.start_pose[0]), float(self.start_pose[1]))))
        return cmds

    def reset_commands(self) -> list[bytes]:
        """The robot and empty per-step layers; also forgets what frames sent."""
        self._reset_state()
        cmds = [delete("/run")]
        for name, colour in VARIANTS.items():
            cmds.append(set_mesh(f"/run/robot/{name}/body", robot_mesh(), colour))
            cmds.append(set_mesh(f"/run/robot/{name}/halo", disc_mesh(1.1, 0.02), colour, opacity=0.45))
            cmds.append(set_visible(f"/run/robot/{name}", name == "navigate"))
        cmds.append(set_mesh("/run/robot/heading", heading_mesh(), Palette.HEADING))
        cmds.append(set_visible("/run/robot", False))  # until the first pose
        # a ring around the node, not a ball over it: the robot is often right there
        cmds.append(set_mesh("/run/localized", ring_mesh(0.32, 0.6, NODE_Z), Palette.LOCALIZED))
        cmds.append(set_visible("/run/localized", False))
        if self.start_pose is not None:
            cmds.append(set_matrix("/run/robot", pose_matrix(*map(float, self.start_pose))))
            cmds.append(set_visible("/run/robot", True))
        return cmds

    # -- every step -------------------------------------------------------------------------------------

    def node_xy(self, node: int | None) -> np.ndarray | None:
        if node is None or self.nodes is None or not 0 <= node < len(self.nodes):
            return None
        return self.nodes[node, :2]

    def frame_commands(self, view: StepView, moving: dict[int, np.ndarray] | None = None) -> list[bytes]:
        cmds: list[bytes] = []
        if view.pose is not None:
            if self._pose is None:
                cmds.append(set_visible("/run/robot", True))
            cmds.append(set_matrix("/run/robot", pose_matrix(*view.pose)))
            self._add_trail(cmds, view)
            self._pose = view.pose
        if view.variant != self._variant:
            for name in VARIANTS:
                cmds.append(set_visible(f"/run/robot/{name}", name == view.variant))
            self._variant = view.variant
        if moving:
            self._move_bodies(cmds, moving)
        route = tuple(view.route)
        if route != self._route:
            self._draw_route(cmds, route)
        self._draw_localized(cmds, view)
        self._draw_plan(cmds, view)
        return cmds

    def _draw_route(self, cmds: list[bytes], route: tuple[int, ...]) -> None:
        """One object per hop, added and deleted as the route changes: a new route mostly shares
        its tail (toward the same goal) with the last one, so a step sends a few hops, not all."""
        hops = {(a, b) for a, b in zip(route[:-1], route[1:], strict=True)
                if self.node_xy(a) is not None and self.node_xy(b) is not None and a != b}
        for a, b in sorted(self._hops - hops):
            cmds.append(delete(f"/run/route/{a}-{b}"))
        for a, b in sorted(hops - self._hops):
            pts = np.stack([self.node_xy(a), self.node_xy(b)])
            cmds.append(set_mesh(f"/run/route/{a}-{b}/band", strip(pts, 0.35, ROUTE_Z), Palette.ROUTE))
            # and a line, one pixel wide however far the camera: from afar the band is thinner than that
            seg = np.c_[pts, np.full(2, ROUTE_Z + 0.01)][None]
            cmds.append(set_lines(f"/run/route/{a}-{b}/line", seg, Palette.ROUTE))
        self._hops, self._route = hops, route

    def _add_trail(self, cmds: list[bytes], view: StepView) -> None:
        assert view.pose is not None
        self._trail.append((np.asarray(view.pose[:2], np.float64), view.variant))
        n = len(self._trail)
        chunk = (n - 2) // TRAIL_CHUNK if n >= 2 else 0
        start = chunk * TRAIL_CHUNK
        part = self._trail[start:n]
        if len(part) < 2:
            return
        mesh_parts, colours = [], []
        for (a, _), (b, variant) in zip(part[:-1], part[1:], strict=True):
            v, f = strip(np.stack([a, b]), 0.18, TRAIL_Z)
            if len(v):
                mesh_parts.append((v, f))
                colours.append(np.repeat(rgb01(VARIANTS[variant])[None], len(v), 0))
        if not mesh_parts:
            return
        offsets = np.cumsum([0] + [len(v) for v, _ in mesh_parts[:-1]])
        mesh = (np.vstack([v for v, _ in mesh_parts]),
                np.vstack([f + o for (_, f), o in zip(mesh_parts, offsets, strict=True)]).astype(np.uint32))
        cmds.append(set_mesh(f"/run/trail/{chunk:04d}", mesh, 0xFFFFFF, vertex_colours=np.vstack(colours)))

    def _move_bodies(self, cmds: list[bytes], moving: dict[int, np.ndarray]) -> None:
        names = {b.body_id: b.name for b in self.geometry.moving} if self.geometry else {}
        for body_id, matrix in moving.items():
            name = names.get(body_id)
            if name is None:
                continue
            visible = bool(matrix[2, 3] > -1.0)  # the world parks unused obstacles below the ground
            last = self._moving.get(body_id)
            if last is not None and last[0] == visible and np.allclose(last[1], matrix, atol=1e-4):
                continue
            if last is None or last[0] != visible:
                cmds.append(set_visible(f"/world/moving/{name}", visible))
            cmds.append(set_matrix(f"/world/moving/{name}", matrix))
            self._moving[body_id] = (visible, matrix.copy())

    def _draw_localized(self, cmds: list[bytes], view: StepView) -> None:
        node = view.node if not view.lost else None
        if node == self._node:
            if node is not None and view.pose is not None:
                self._link(cmds, view, node)
            return
        xy = self.node_xy(node)
        if xy is None:
            cmds.append(set_visible("/run/localized", False))
            cmds.append(delete("/run/link"))
        else:
            cmds.append(set_matrix("/run/localized", pose_matrix(xy[0], xy[1], 0.0, NODE_Z)))
            cmds.append(set_visible("/run/localized", True))
            self._link(cmds, view, node)
        self._node = node

    def _link(self, cmds: list[bytes], view: StepView, node: int) -> None:
        """A thin green line from the robot to the node it is localized at."""
        xy = self.node_xy(node)
        if xy is None or view.pose is None:
            return
        cmds.append(set_mesh("/run/link", strip(np.stack([view.pose[:2], xy]), 0.08, NODE_Z),
                             Palette.LOCALIZED))

    def subgoal_positions(self, view: StepView) -> list[tuple[np.ndarray, bool]]:
        """World (x, y) of each imagined subgoal and whether it is novel (placed ahead of the robot)."""
        assert view.plan is not None
        out = []
        for k, node in enumerate(view.plan.subgoal_nodes):
            xy = self.node_xy(node)
            if xy is None and view.pose is not None:
                x, y, yaw = view.pose
                xy = np.array([x + (k + 1) * math.cos(yaw), y + (k + 1) * math.sin(yaw)])
            if xy is not None:
                out.append((np.asarray(xy, np.float64), node is None))
        return out

    def _draw_plan(self, cmds: list[bytes], view: StepView) -> None:
        if view.plan is None or view.mode != "recover":
            if self._plan_drawn:
                cmds.append(delete("/run/plan"))
                self._plan_drawn = False
            return
        goals = self.subgoal_positions(view)
        if goals:
            mapped = [xy for xy, novel in goals if not novel]
            novel = [xy for xy, novel in goals if novel]
            for name, pts, colour in (("subgoals", mapped, Palette.PLAN), ("novel", novel, Palette.NOVEL)):
                if pts:
                    c = np.c_[np.asarray(pts), np.full(len(pts), PLAN_Z)]
                    cmds.append(set_mesh(f"/run/plan/{name}", spheres(c, 0.35), colour))
                else:
                    cmds.append(delete(f"/run/plan/{name}"))
            path = np.vstack([np.asarray(view.pose[:2]) if view.pose else goals[0][0]] + [xy for xy, _ in goals])
            cmds.append(set_mesh("/run/plan/path", strip(path, 0.16, PLAN_Z), Palette.PLAN))
        cands = [self.node_xy(n) for n in view.plan.candidate_nodes]
        cands = [c for c in cands if c is not None]
        if cands:
            c = np.c_[np.asarray(cands), np.full(len(cands), PLAN_Z - 0.2)]
            cmds.append(set_mesh("/run/plan/candidates", spheres(c, 0.2), Palette.CANDIDATE, opacity=0.8))
        else:
            cmds.append(delete("/run/plan/candidates"))
        self._plan_drawn = True
