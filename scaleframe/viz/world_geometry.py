"""A world's geometry, read from its compiled MuJoCo model, as triangle meshes to draw.

Every geom becomes triangles in one of two sets:

- **static**: geoms of the world body and of bodies fixed to it, placed once at their world pose
  (``data.geom_xpos`` / ``geom_xmat``) and merged by colour, so a scenario of hundreds of geoms is a
  handful of draw calls in the browser;
- **moving**: geoms of mocap bodies (the shuttle bus, pedestrians, the pool of novel obstacles) and
  of bodies below them, kept in their body's frame so that one transform a step moves them.

Articulated trees (any with a joint: the robot) are left out: the visualizer draws the robot as
its own marker, in a colour that says whether it is localized. Geoms that the renderer would not
show (alpha 0, or in group 3 and above, where this world puts collision-only shapes) and tiny ones
are skipped, and counted with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

#: geoms smaller than this bounding radius (m) are not worth a draw call from a bird's-eye view
MIN_RADIUS_M = 0.01
#: MuJoCo's viewer shows groups 0-2 by default; higher groups hold helper and collision shapes
MAX_VISIBLE_GROUP = 2
#: an infinite plane (size 0) is drawn this far (m) from its origin
INFINITE_PLANE_HALF_M = 500.0

Mesh = tuple[np.ndarray, np.ndarray]  # float32 [V, 3] vertices, uint32 [F, 3] triangles


@dataclass
class ColouredMesh:
    """Triangles of one colour: ``rgba`` in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


@dataclass
class MovingBody:
    """A body that moves during a trial: its meshes in the body frame, updated from ``data.xpos``."""

    body_id: int
    name: str
    meshes: list[ColouredMesh]


@dataclass
class WorldGeometry:
    """What to draw of a world; ``drawn`` and ``skipped`` account for every geom of the model."""

    static: list[ColouredMesh]
    moving: list[MovingBody]
    drawn: list[int] = field(default_factory=list)
    skipped: dict[int, str] = field(default_factory=dict)  # geom id -> "invisible", "tiny", "robot", ...
    bounds: tuple[float, float, float, float] = (-1.0, -1.0, 1.0, 1.0)  # x_min, y_min, x_max, y_max

    @property
    def num_triangles(self) -> int:
        return sum(len(m.faces) for m in self.static) + sum(len(m.faces) for b in self.moving for m in b.meshes)


# -- primitives as triangles, in the geom's frame (MuJoCo's conventions: z is a cylinder's axis) --------


def box_mesh(half: np.ndarray) -> Mesh:
    sx, sy, sz = (float(v) for v in half[:3])
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)], np.float32)
    # two triangles per face, wound outward (the material is double-sided anyway)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], np.uint32)
    return corners, faces


def cylinder_mesh(radius: float, half_height: float, n: int = 16) -> Mesh:
    a = np.arange(n) * 2 * math.pi / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], 1)
    v = np.vstack([np.c_[ring, np.full(n, -half_height)], np.c_[ring, np.full(n, half_height)],
                   [[0, 0, -half_height], [0, 0, half_height]]]).astype(np.float32)
    i, j = np.arange(n), (np.arange(n) + 1) % n
    sides = np.vstack([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    caps = np.vstack([np.stack([np.full(n, 2 * n), j, i], 1), np.stack([np.full(n, 2 * n + 1), n + i, n + j], 1)])
    return v, np.vstack([sides, caps]).astype(np.uint32)


def ellipsoid_mesh(radii: np.ndarray, n_lon: int = 12, n_lat: int = 7, stretch: float = 0.0) -> Mesh:
    """A closed ellipsoid; ``stretch`` > 0 pulls the hemispheres apart along z (a capsule)."""
    lat = np.linspace(0, math.pi, n_lat + 2)[1:-1]
    lon = np.arange(n_lon) * 2 * math.pi / n_lon
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    unit = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1).reshape(-1, 3)
    v = np.vstack([unit, [[0, 0, 1], [0, 0, -1]]]) * np.asarray(radii, np.float64)[:3]
    v[:, 2] += np.sign(v[:, 2]) * stretch
    top, bottom = len(unit), len(unit) + 1
    faces = []
    for r in range(n_lat - 1):
        for c in range(n_lon):
            a, b = r * n_lon + c, r * n_lon + (c + 1) % n_lon
            faces += [(a, a + n_lon, b), (b, a + n_lon, b + n_lon)]
    faces += [(top, c, (c + 1) % n_lon) for c in range(n_lon)]
    last = (n_lat - 1) * n_lon
    faces += [(bottom, last + (c + 1) % n_lon, last + c) for c in range(n_lon)]
    return v.astype(np.float32), np.asarray(faces, np.uint32)


def geom_mesh(model: mujoco.MjModel, g: int) -> Mesh | None:
    """Triangles of geom ``g`` in its own frame, or None for a type that is not drawn (height fields)."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    t = mujoco.mjtGeom
    if kind == t.mjGEOM_PLANE:
        hx = float(size[0]) or INFINITE_PLANE_HALF_M
        hy = float(size[1]) or INFINITE_PLANE_HALF_M
        v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], np.float32)
        return v, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    if kind == t.mjGEOM_BOX:
        return box_mesh(size)
    if kind == t.mjGEOM_CYLINDER:
        return cylinder_mesh(float(size[0]), float(size[1]))
    if kind == t.mjGEOM_SPHERE:
        return ellipsoid_mesh(np.full(3, size[0]))
    if kind == t.mjGEOM_ELLIPSOID:
        return ellipsoid_mesh(size)
    if kind == t.mjGEOM_CAPSULE:
        return ellipsoid_mesh(np.full(3, size[0]), stretch=float(size[1]))
    if kind == t.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        fa, fn = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        return (np.asarray(model.mesh_vert[va:va + vn], np.float32),
                np.asarray(model.mesh_face[fa:fa + fn], np.uint32))
    return None


# -- colours --------------------------------------------------------------------------------------------


def geom_rgba(model: mujoco.MjModel, g: int, texture_means: dict[int, np.ndarray] | None = None
              ) -> np.ndarray:
    """The colour the renderer gives geom ``g``: its material's rgba times its texture's mean colour.

    A texture is reduced to its mean so that a facade's checker pattern still reads as that
    building's colour from above without shipping textures to the browser.
    """
    mat = int(model.geom_matid[g])
    if mat < 0:
        return np.asarray(model.geom_rgba[g], np.float64).copy()
    rgba = np.asarray(model.mat_rgba[mat], np.float64).copy()
    roles = np.atleast_1d(model.mat_texid[mat])
    tex = next((int(x) for x in roles if x >= 0), -1)  # the RGB role first, else any texture
    if tex >= 0:
        cache = texture_means if texture_means is not None else {}
        if tex not in cache:
            adr = int(model.tex_adr[tex])
            n = int(model.tex_width[tex]) * int(model.tex_height[tex]) * int(model.tex_nchannel[tex])
            pixels = np.asarray(model.tex_data[adr:adr + n], np.float64).reshape(-1, int(model.tex_nchannel[tex]))
            cache[tex] = pixels[:, :3].mean(0) / 255.0
        rgba[:3] *= cache[tex]
    return rgba


def _colour_key(rgba: np.ndarray) -> tuple[float, float, float, float]:
    q = np.round(np.clip(rgba, 0, 1) * 255) / 255  # merge colours that differ below one 8-bit step
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def _merge(parts: dict[tuple[float, float, float, float], list[Mesh]]) -> list[ColouredMesh]:
    out = []
    for rgba, meshes in parts.items():
        offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
        vertices = np.vstack([v for v, _ in meshes]).astype(np.float32)
        faces = np.vstack([f + o for (_, f), o in zip(meshes, offsets, strict=True)]).astype(np.uint32)
        out.append(ColouredMesh(vertices, faces, rgba))
    return out


# -- the whole world -------------------------------------------------------------------------------------


def _articulated_roots(model: mujoco.MjModel) -> set[int]:
    """Root bodies (children of the world) whose tree has a joint: the robot."""
    return {int(model.body_rootid[b]) for b in range(1, model.nbody) if model.body_jntnum[b] > 0}


def _moving_bodies(model: mujoco.MjModel, skip_roots: set[int]) -> set[int]:
    """Bodies under a mocap body: they move without joints, set by the world every step."""
    moving = set()
    for b in range(1, model.nbody):
        if int(model.body_rootid[b]) in skip_roots:
            continue
        a = b
        while a > 0 and model.body_mocapid[a] < 0:
            a = int(model.body_parentid[a])
        if a > 0:
            moving.add(b)
    return moving


def world_geometry(model: mujoco.MjModel, data: mujoco.MjData) -> WorldGeometry:
    """Read every geom of ``model`` (posed by ``data``, after ``mj_forward``) into meshes to draw."""
    skip_roots = _articulated_roots(model)
    moving_ids = _moving_bodies(model, skip_roots)
    textures: dict[int, np.ndarray] = {}
    static_parts: dict[tuple[float, float, float, float], list[Mesh]] = {}
    moving_parts: dict[int, dict[tuple[float, float, float, float], list[Mesh]]] = {}
    drawn: list[int] = []
    skipped: dict[int, str] = {}
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        rgba = geom_rgba(model, g, textures)
        kind = int(model.geom_type[g])
        if body > 0 and int(model.body_rootid[body]) in skip_roots:
            skipped[g] = "robot"
            continue
        if rgba[3] < 0.05 or int(model.geom_group[g]) > MAX_VISIBLE_GROUP:
            skipped[g] = "invisible"
            continue
        if kind != mujoco.mjtGeom.mjGEOM_PLANE and float(model.geom_rbound[g]) < MIN_RADIUS_M:
            skipped[g] = "tiny"
            continue
        mesh = geom_mesh(model, g)
        if mesh is None:
            skipped[g] = "unsupported"
            continue
        v, f = mesh
        key = _colour_key(rgba)
        if body in moving_ids:
            # in the body's frame: the geom's offset from its body is fixed
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            v = v @ rot.reshape(3, 3).T.astype(np.float32) + model.geom_pos[g].astype(np.float32)
            moving_parts.setdefault(body, {}).setdefault(key, []).append((v, f))
        else:
            v = v @ data.geom_xmat[g].reshape(3, 3).T.astype(np.float32) + data.geom_xpos[g].astype(np.float32)
            static_parts.setdefault(key, []).append((v, f))
            if kind != mujoco.mjtGeom.mjGEOM_PLANE:  # the ground plane would swamp the bounds
                lo, hi = np.minimum(lo, v[:, :2].min(0)), np.maximum(hi, v[:, :2].max(0))
        drawn.append(g)
    moving = [MovingBody(b, model.body(b).name or f"body{b}", _merge(parts))
              for b, parts in sorted(moving_parts.items())]
    bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])) if np.all(np.isfinite(lo)) \
        else (-1.0, -1.0, 1.0, 1.0)
    return WorldGeometry(_merge(static_parts), moving, drawn, skipped, bounds)


def body_matrix(data: Any, body_id: int) -> np.ndarray:
    """The 4x4 world pose of a body from ``data.xpos`` / ``xmat``."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(data.xmat[body_id]).reshape(3, 3)
    m[:3, 3] = data.xpos[body_id]
    return m
