"""The scenario as MJCF: ground, paths, buildings and props from a layout, plus moving things.

Entities own their MJCF: the arena builds the scenery and the mocap bodies (shuttle bus,
pedestrians, a pool of hidden novel obstacles); the robot is attached to it. Every scenery geom
has contype 2 and conaffinity 0, so scenery never collides with scenery and only the robot's
chassis (conaffinity 2) makes contacts: any contact is a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dm_control import mjcf
from scaleframe_worlds.mujoco_scout.layout import (
    MARKER_COLOURS,
    MARKER_SIZE,
    N_BUILDING_MATERIALS,
    N_CROWN_MATERIALS,
    Block,
    Layout,
)
from scaleframe_worlds.mujoco_scout.robot.scout_mini import SCENERY_CONTYPE, ScoutMini

HIDDEN_Z = -50.0  # pooled obstacles wait below the ground, out of sight and out of reach
PATH_Z = 0.004  # half-thickness of the path slabs: above the ground plane, below the wheels
#: the novel obstacles of the pool, in the order they are allocated: (kind, full size, rgba)
OBSTACLE_KINDS: tuple[tuple[str, tuple[float, float, float], tuple[float, ...]], ...] = (
    ("car", (4.2, 1.8, 1.5), (0.7, 0.1, 0.1, 1)),
    ("barrier", (2.0, 0.3, 1.0), (0.95, 0.55, 0.05, 1)),
    ("bin", (0.7, 0.7, 1.1), (0.15, 0.35, 0.15, 1)),
)
SKY_TOP = (0.45, 0.65, 0.9)
SKY_HORIZON = (0.95, 0.95, 1.0)
BUS_SIZE = (8.0, 2.4, 2.9)
BUS_SPEED = 4.0  # m/s along its loop
WALK_SPEED = 1.2  # m/s


@dataclass(frozen=True)
class ArenaBodies:
    """Names of the moving bodies, for the world to find their mocap indices."""

    bus: str | None
    walkers: tuple[str, ...]
    obstacles: tuple[tuple[str, str, tuple[float, float, float]], ...]  # name, kind, size


def _palette(rng: np.random.Generator) -> list[tuple[str, tuple, tuple, tuple]]:
    """Facade textures: (builtin, rgb1, rgb2, texrepeat), varied so buildings differ."""
    out = []
    for i in range(N_BUILDING_MATERIALS):
        base = rng.uniform(0.25, 0.9, 3)
        window = np.clip(base * rng.uniform(0.2, 0.5) + [0.05, 0.08, 0.12], 0, 1)
        builtin = ("checker", "gradient", "checker")[i % 3]
        repeat = (float(rng.integers(2, 8)), float(rng.integers(1, 5)))
        out.append((builtin, tuple(base), tuple(window), repeat))
    return out


def _cylinder(x: float, y: float, z0: float, z1: float, r: float, n: int = 8, turn: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray]:
    """A closed n-sided prism: vertices [2n + 2, 3] and triangles [4n, 3]."""
    a = np.arange(n) * 2 * np.pi / n + turn
    ring = np.stack([x + r * np.cos(a), y + r * np.sin(a)], 1)
    v = np.vstack([np.c_[ring, np.full(n, z0)], np.c_[ring, np.full(n, z1)],
                   [[x, y, z0], [x, y, z1]]])
    i, j = np.arange(n), (np.arange(n) + 1) % n
    sides = np.vstack([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)])
    caps = np.vstack([np.stack([np.full(n, 2 * n), j, i], 1),
                      np.stack([np.full(n, 2 * n + 1), n + i, n + j], 1)])
    return v, np.vstack([sides, caps])


def _ellipsoid(centre: tuple[float, float, float], radii: tuple[float, float, float],
               n_lon: int = 8, n_lat: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A low-poly closed ellipsoid (poles + latitude rings)."""
    lat = np.linspace(0, np.pi, n_lat + 2)[1:-1]
    lon = np.arange(n_lon) * 2 * np.pi / n_lon
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    unit = np.stack([np.sin(la) * np.cos(lo), np.sin(la) * np.sin(lo), np.cos(la)], -1)
    v = np.vstack([[[0, 0, 1]], unit.reshape(-1, 3), [[0, 0, -1]]]) * radii + centre
    faces = []
    top, bottom = 0, len(v) - 1
    for k in range(n_lon):
        k1 = (k + 1) % n_lon
        faces.append((top, 1 + k, 1 + k1))
        for r in range(n_lat - 1):
            a, b = 1 + r * n_lon + k, 1 + r * n_lon + k1
            c, d = a + n_lon, b + n_lon
            faces += [(a, c, d), (a, d, b)]
        last = 1 + (n_lat - 1) * n_lon
        faces.append((bottom, last + k1, last + k))
    return v, np.array(faces)


class Arena:
    """Builds the MJCF of one layout; ``mjcf_model`` is the root to compile."""

    def __init__(self, layout: Layout, image_size: int, n_walkers: int, shuttle: bool,
                 obstacle_pool: int) -> None:
        self.layout = layout
        self.mjcf_model = mjcf.RootElement(model=f"scout_{layout.scenario}")
        self.robot = ScoutMini(image_size=(image_size, image_size))
        rng = np.random.default_rng([layout.seed, 7])
        self._options(image_size)
        self._materials(rng)
        self._scenery()
        self.bodies = self._movers(n_walkers if layout.walker_routes else 0,
                                   shuttle and layout.bus_loop is not None, obstacle_pool)
        self.mjcf_model.attach(self.robot.mjcf_model)

    # -- global settings ---------------------------------------------------------------------

    def _options(self, image_size: int) -> None:
        root = self.mjcf_model
        root.option.timestep = 0.02
        # the velocity servos are stiff; implicit damping keeps them stable at a 20 ms step
        root.option.integrator = "implicitfast"
        root.option.gravity = (0, 0, -9.81)
        w, h = self.layout.size
        extent = float(math.hypot(w, h))
        root.statistic.extent = extent
        root.statistic.center = (0, 0, 0)
        vis = root.visual
        # znear / zfar are fractions of the extent: a 5 cm near plane, 400 m far plane
        vis.map.znear = 0.05 / extent
        vis.map.zfar = 400.0 / extent
        vis.quality.shadowsize = 0  # no shadow maps
        vis.quality.offsamples = 0  # no multisampling
        vis.get_children("global").offwidth = max(640, image_size)
        vis.get_children("global").offheight = max(480, image_size)
        vis.headlight.ambient = (0.3, 0.3, 0.3)
        vis.headlight.diffuse = (0.3, 0.3, 0.3)
        vis.headlight.specular = (0, 0, 0)
        root.default.geom.contype = SCENERY_CONTYPE
        root.default.geom.conaffinity = 0
        root.default.geom.solref = (0.02, 1)

    def _materials(self, rng: np.random.Generator) -> None:
        asset = self.mjcf_model.asset
        asset.add("texture", name="sky", type="skybox", builtin="gradient", width=64, height=64,
                  rgb1=SKY_TOP, rgb2=SKY_HORIZON)
        grass = asset.add("texture", name="grass", type="2d", builtin="checker", width=64,
                          height=64, rgb1=(0.3, 0.5, 0.2), rgb2=(0.34, 0.55, 0.22))
        w, h = self.layout.size
        # coarse ground: one checker tile every 4 m
        asset.add("material", name="grass", texture=grass, texrepeat=(w / 8, h / 8))
        stone = asset.add("texture", name="paving", type="2d", builtin="checker", width=32,
                          height=32, rgb1=(0.62, 0.6, 0.55), rgb2=(0.68, 0.66, 0.6))
        asset.add("material", name="path", texture=stone, texrepeat=(2, 2))
        asset.add("material", name="road", rgba=(0.25, 0.25, 0.27, 1))
        asset.add("material", name="square", texture=stone, texrepeat=(w / 6, h / 6))
        for i, (builtin, rgb1, rgb2, repeat) in enumerate(_palette(rng)):
            tex = asset.add("texture", name=f"facade{i}", type="2d", builtin=builtin,
                            width=32, height=32, rgb1=rgb1, rgb2=rgb2)
            asset.add("material", name=f"facade{i}", texture=tex, texrepeat=repeat)
            asset.add("material", name=f"roof{i}", rgba=(*np.asarray(rgb1) * 0.6, 1))
        for i in range(N_CROWN_MATERIALS):
            g = 0.3 + 0.12 * i
            asset.add("material", name=f"crown{i}", rgba=(0.15 + 0.05 * i, g, 0.1, 1))
        asset.add("material", name="trunk", rgba=(0.35, 0.25, 0.15, 1))
        asset.add("material", name="hedge0", rgba=(0.12, 0.35, 0.1, 1))
        asset.add("material", name="hedge1", rgba=(0.2, 0.42, 0.12, 1))
        for i, rgb in enumerate(((0.45, 0.3, 0.15), (0.3, 0.3, 0.32), (0.2, 0.35, 0.5))):
            asset.add("material", name=f"bench{i}", rgba=(*rgb, 1))
        asset.add("material", name="metal", rgba=(0.2, 0.2, 0.22, 1))
        asset.add("material", name="lamp", rgba=(1.0, 0.95, 0.7, 1), emission=0.6)
        asset.add("material", name="water", rgba=(0.3, 0.5, 0.7, 1))
        for i, rgb in enumerate(MARKER_COLOURS):
            asset.add("material", name=f"marker{i}", rgba=(*rgb, 1))

    # -- static scenery ----------------------------------------------------------------------

    def _scenery(self) -> None:
        wb = self.mjcf_model.worldbody
        lay = self.layout
        w, h = lay.size
        wb.add("light", name="sun", directional=True, castshadow=False, pos=(0, 0, 50),
               dir=(-0.3, -0.2, -1), diffuse=(0.7, 0.7, 0.7), ambient=(0.3, 0.3, 0.3),
               specular=(0, 0, 0))
        wb.add("geom", name="ground", type="plane", size=(w / 2 + 30, h / 2 + 30, 1),
               material="grass", contype=0, conaffinity=0)
        flat = {"contype": 0, "conaffinity": 0}
        for path in lay.paths:
            pts = np.array(path.points)
            if path.closed:
                pts = np.vstack([pts, pts[:1]])
            mat = "road" if path.kind == "road" else "path"
            z = PATH_Z * (2 if path.kind == "road" else 1)
            for i in range(len(pts) - 1):
                a, b = pts[i], pts[i + 1]
                mid, d = (a + b) / 2, b - a
                wb.add("geom", type="box", material=mat, pos=(*mid, z), **flat,
                       size=(np.linalg.norm(d) / 2, path.width / 2, z),
                       euler=(0, 0, math.degrees(math.atan2(d[1], d[0]))))
            for a in pts[1:-1] if not path.closed else pts[:-1]:
                # a round joint so bends have no notch
                wb.add("geom", type="cylinder", material=mat, pos=(*a, z), **flat,
                       size=(path.width / 2, z))
        for sq in lay.squares:
            wb.add("geom", type="box", material="square", pos=(sq.x, sq.y, PATH_Z * 3), **flat,
                   size=(sq.sx / 2, sq.sy / 2, PATH_Z * 3), euler=(0, 0, math.degrees(sq.yaw)))
        for b in lay.buildings:
            self._box(b, f"facade{b.material}")
            roof = Block(b.x, b.y, b.sx * 1.04, b.sy * 1.04, 0.4, b.yaw, b.material)
            self._box(roof, f"roof{b.material}", z0=b.sz, collide=False)
        for b in lay.hedges:
            self._box(b, f"hedge{b.material}")
        for b in lay.benches:
            self._box(Block(b.x, b.y, b.sx, b.sy, 0.45, b.yaw), f"bench{b.material}")
            back = Block(b.x, b.y, b.sx, 0.08, 0.45, b.yaw)
            self._box(back, f"bench{b.material}", z0=0.45, collide=False)
        for x, y, r in lay.fountains:
            wb.add("geom", type="cylinder", material="square", pos=(x, y, 0.3), size=(r, 0.3))
            wb.add("geom", type="cylinder", material="water", pos=(x, y, 0.6),
                   size=(r * 0.85, 0.02), contype=0)
        # software GL pays per draw call: trees and lamps are drawn as a few merged meshes, and
        # collide through invisible primitives (group 3 is not rendered)
        hidden = {"group": 3, "rgba": (0, 0, 0, 0)}
        trunks, crowns = [], [[] for _ in range(N_CROWN_MATERIALS)]
        for t in lay.trees:
            wb.add("geom", type="cylinder", pos=(t.x, t.y, t.height / 2),
                   size=(t.trunk, t.height / 2), **hidden)
            trunks.append(_cylinder(t.x, t.y, 0.0, t.height, t.trunk))
            crowns[t.material].append(_ellipsoid((t.x, t.y, t.height),
                                                 (t.crown, t.crown, t.crown * 1.2)))
        poles, heads = [], []
        for x, y in lay.lamps:
            wb.add("geom", type="cylinder", pos=(x, y, 2.0), size=(0.06, 2.0), **hidden)
            poles.append(_cylinder(x, y, 0.0, 4.0, 0.06))
            heads.append(_ellipsoid((x, y, 4.1), (0.2, 0.2, 0.2)))
        markers = [[] for _ in MARKER_COLOURS]
        side, height = MARKER_SIZE
        for m in lay.markers:
            wb.add("geom", type="box", pos=(m.x, m.y, height / 2), size=(side / 2, side / 2, height / 2),
                   **hidden)
            r = side / math.sqrt(2)  # a square column: a 4-sided prism turned by 45 degrees
            markers[m.lower].append(_cylinder(m.x, m.y, 0.0, height / 2, r, n=4, turn=math.pi / 4))
            markers[m.upper].append(_cylinder(m.x, m.y, height / 2, height, r, n=4, turn=math.pi / 4))
        for name, parts, material in [("trunks", trunks, "trunk"), ("poles", poles, "metal"),
                                      ("heads", heads, "lamp"),
                                      *((f"markers{i}", c, f"marker{i}") for i, c in enumerate(markers)),
                                      *((f"crowns{i}", c, f"crown{i}")
                                        for i, c in enumerate(crowns))]:
            self._mesh(name, parts, material)
        # a fence around the scenario: the robot cannot leave it
        for cx, cy, sx, sy in ((0, h / 2, w / 2, 0.1), (0, -h / 2, w / 2, 0.1),
                               (w / 2, 0, 0.1, h / 2), (-w / 2, 0, 0.1, h / 2)):
            wb.add("geom", name=f"fence_{cx:+.0f}_{cy:+.0f}", type="box", material="metal",
                   pos=(cx, cy, 0.5), size=(sx, sy, 0.5))

    def _mesh(self, name: str, parts: list[tuple[np.ndarray, np.ndarray]], material: str
              ) -> None:
        if not parts:
            return
        verts, faces, base = [], [], 0
        for v, f in parts:
            verts.append(v)
            faces.append(f + base)
            base += len(v)
        self.mjcf_model.asset.add("mesh", name=name, vertex=np.concatenate(verts).ravel(),
                                  face=np.concatenate(faces).ravel())
        self.mjcf_model.worldbody.add("geom", type="mesh", mesh=name, material=material,
                                      contype=0, conaffinity=0, mass=0)

    def _box(self, b: Block, material: str, z0: float = 0.0, collide: bool = True) -> None:
        self.mjcf_model.worldbody.add(
            "geom", type="box", material=material, pos=(b.x, b.y, z0 + b.sz / 2),
            size=(b.sx / 2, b.sy / 2, b.sz / 2), euler=(0, 0, math.degrees(b.yaw)),
            contype=SCENERY_CONTYPE if collide else 0)

    # -- moving things: mocap bodies the world moves every control step ----------------------

    def _movers(self, n_walkers: int, shuttle: bool, pool: int) -> ArenaBodies:
        wb = self.mjcf_model.worldbody
        bus = None
        if shuttle:
            body = wb.add("body", name="bus", mocap=True, pos=(0, 0, HIDDEN_Z))
            sx, sy, sz = BUS_SIZE
            body.add("geom", type="box", size=(sx / 2, sy / 2, sz / 2 - 0.2), pos=(0, 0, sz / 2),
                     rgba=(0.95, 0.95, 0.92, 1))
            body.add("geom", type="box", size=(sx / 2 + 0.01, sy / 2 + 0.01, 0.4),
                     pos=(0, 0, sz * 0.62), rgba=(0.1, 0.15, 0.2, 1), contype=0)
            bus = "bus"
        walkers = []
        for i in range(n_walkers):
            body = wb.add("body", name=f"walker{i}", mocap=True, pos=(0, 0, HIDDEN_Z))
            shirt = (0.2 + 0.6 * ((i * 37) % 10) / 10, 0.3, 0.8 - 0.5 * ((i * 53) % 10) / 10, 1)
            body.add("geom", type="capsule", size=(0.22, 0.5), pos=(0, 0, 0.75), rgba=shirt)
            body.add("geom", type="sphere", size=(0.12,), pos=(0, 0, 1.55),
                     rgba=(0.85, 0.7, 0.55, 1), contype=0)
            walkers.append(f"walker{i}")
        obstacles = []
        for i in range(pool):
            kind, size, rgba = OBSTACLE_KINDS[i % len(OBSTACLE_KINDS)]
            body = wb.add("body", name=f"obstacle{i}", mocap=True, pos=(0, 0, HIDDEN_Z))
            if kind == "bin":
                body.add("geom", type="cylinder", size=(size[0] / 2, size[2] / 2),
                         pos=(0, 0, size[2] / 2), rgba=rgba)
            else:
                body.add("geom", type="box", size=tuple(s / 2 for s in size),
                         pos=(0, 0, size[2] / 2), rgba=rgba)
            obstacles.append((f"obstacle{i}", kind, size))
        return ArenaBodies(bus, tuple(walkers), tuple(obstacles))
