"""The Scout mini: a planar, body-frame velocity-actuated base with show wheels and a camera.

Skid-steer friction on four wheel contacts turns in place far slower than commanded unless the
friction model is tuned per surface; the navigation stack only needs the commanded (v, w) to be
met, so the base slides and yaws on three joints and three velocity actuators act along the
chassis' own axes (site transmissions). The wheels spin at their kinematic speed for the camera
and the odometry, but carry no load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dm_control import mjcf


@dataclass(frozen=True)
class ScoutMiniSpec:
    """Dimensions and limits; every figure is listed with its source in README.md."""

    length: float = 0.61  # m, outer, wheels included
    width: float = 0.58
    height: float = 0.24
    wheelbase: float = 0.46  # front to rear axle
    track: float = 0.42  # left to right wheel centres
    wheel_radius: float = 0.085
    wheel_width: float = 0.08
    mass: float = 23.0  # kg, total
    wheel_mass: float = 0.75
    ground_clearance: float = 0.04  # bottom of the collision box above the ground
    v_max: float = 3.0  # m/s
    w_max: float = 2.52  # rad/s (2.5235 in the vendor's SDK)
    camera_height: float = 0.4  # m above the ground
    camera_forward: float = 0.2  # m ahead of the base centre
    camera_pitch_deg: float = 5.0  # tilted down so the path ahead fills part of the frame
    hfov_deg: float = 69.0  # the paper's RealSense D435 colour camera
    response_time: float = 0.1  # s, first-order time constant of the forward and yaw loops
    # sideways the tyres grip: a stiff loop keeps the base from drifting out of its arc (a soft
    # one loses v / (1 + w^2 tau_f tau_l) of the forward speed on a curve)
    lateral_response_time: float = 0.005
    max_lateral_accel: float = 10.0  # about 1 g of tyre grip
    max_accel: float = 5.0  # m/s^2, force limit of the forward / lateral loops
    max_yaw_accel: float = 10.0  # rad/s^2

    @property
    def chassis_mass(self) -> float:
        return self.mass - 4 * self.wheel_mass

    @property
    def yaw_inertia(self) -> float:
        # a solid box of the chassis mass plus the wheels as points at their corners
        box = self.chassis_mass * (self.length**2 + self.width**2) / 12.0
        corners = 4 * self.wheel_mass * ((self.wheelbase / 2) ** 2 + (self.track / 2) ** 2)
        return box + corners


SCOUT_MINI = ScoutMiniSpec()

#: contact bits: scenery has contype 2, the chassis conaffinity 2, nothing else collides
SCENERY_CONTYPE = 2


def fovy_deg(hfov_deg: float, width: int, height: int) -> float:
    """Vertical field of view for a horizontal one on an image of ``width`` x ``height``."""
    half = math.radians(hfov_deg) / 2
    return math.degrees(2 * math.atan(math.tan(half) * height / width))


class ScoutMini:
    """The robot entity: owns its MJCF model; attach it to an arena with ``arena.attach(robot)``.

    Joints (after attachment their names gain the prefix ``scout_mini/``): ``x``, ``y`` (slides
    along the world axes) and ``yaw`` (hinge), then four wheel hinges. Actuators: ``forward``,
    ``lateral`` and ``turn``, velocity servos on the chassis site's x, y and z axes, so a control
    is a body-frame velocity (m/s, m/s, rad/s).
    """

    name = "scout_mini"
    wheel_names = ("front_left", "front_right", "rear_left", "rear_right")

    def __init__(self, spec: ScoutMiniSpec = SCOUT_MINI, image_size: tuple[int, int] = (64, 64)
                 ) -> None:
        self.spec = spec
        self.mjcf_model = mjcf.RootElement(model=self.name)
        self._build(image_size)

    def _build(self, image_size: tuple[int, int]) -> None:
        s = self.spec
        root = self.mjcf_model
        root.default.geom.contype = 0  # visual only unless a geom says otherwise
        root.default.geom.conaffinity = 0
        body_mat = root.asset.add("material", name="body", rgba=(0.85, 0.82, 0.2, 1))
        dark = root.asset.add("material", name="dark", rgba=(0.1, 0.1, 0.1, 1))
        tyre = root.asset.add("texture", name="tyre", type="2d", builtin="checker", width=32,
                              height=32, rgb1=(0.08, 0.08, 0.08), rgb2=(0.3, 0.3, 0.3))
        tyre_mat = root.asset.add("material", name="tyre", texture=tyre, texrepeat=(4, 1))

        base = root.worldbody.add("body", name="base", pos=(0, 0, 0))
        base.add("joint", name="x", type="slide", axis=(1, 0, 0))
        base.add("joint", name="y", type="slide", axis=(0, 1, 0))
        base.add("joint", name="yaw", type="hinge", axis=(0, 0, 1))
        half_h = (s.height - s.ground_clearance) / 2
        # the collision box covers the whole footprint, wheels included: any contact it makes
        # with scenery is a collision
        base.add("geom", name="chassis", type="box", size=(s.length / 2, s.width / 2, half_h),
                 pos=(0, 0, s.ground_clearance + half_h), mass=s.chassis_mass,
                 contype=0, conaffinity=SCENERY_CONTYPE, rgba=(0, 0, 0, 0), group=3)
        body_w = s.track - s.wheel_width - 0.02
        base.add("geom", name="shell", type="box", material=body_mat, mass=0,
                 size=(s.length / 2 - 0.03, body_w / 2, 0.06), pos=(0, 0, s.height - 0.09))
        base.add("geom", name="deck", type="box", material=dark, mass=0,
                 size=(0.12, 0.1, 0.03), pos=(-0.05, 0, s.height))
        base.add("geom", name="mast", type="box", material=dark, mass=0,
                 size=(0.015, 0.015, (s.camera_height - s.height) / 2),
                 pos=(s.camera_forward - 0.03, 0, (s.camera_height + s.height) / 2))
        base.add("site", name="chassis", pos=(0, 0, s.ground_clearance + half_h))
        for name in self.wheel_names:
            fx = s.wheelbase / 2 if name.startswith("front") else -s.wheelbase / 2
            fy = s.track / 2 if name.endswith("left") else -s.track / 2
            wheel = base.add("body", name=name, pos=(fx, fy, s.wheel_radius))
            wheel.add("joint", name=name, type="hinge", axis=(0, 1, 0))
            wheel.add("geom", name=name, type="cylinder", size=(s.wheel_radius, s.wheel_width / 2),
                      euler=(90, 0, 0), material=tyre_mat, mass=s.wheel_mass)
        width, height = image_size
        # MuJoCo cameras look along their -z; x to the image right (robot's -y), y up
        pitch = math.radians(s.camera_pitch_deg)
        base.add("camera", name="front", pos=(s.camera_forward, 0, s.camera_height),
                 xyaxes=(0, -1, 0, -math.sin(pitch), 0, math.cos(pitch)),
                 fovy=fovy_deg(s.hfov_deg, width, height))

        m, inertia = s.mass, s.yaw_inertia
        for name, gear, gain, force in (
            ("forward", (1, 0, 0, 0, 0, 0), m / s.response_time, m * s.max_accel),
            ("lateral", (0, 1, 0, 0, 0, 0), m / s.lateral_response_time,
             m * s.max_lateral_accel),
            ("turn", (0, 0, 0, 0, 0, 1), inertia / s.response_time, inertia * s.max_yaw_accel),
        ):
            limit = s.w_max if name == "turn" else s.v_max
            root.actuator.add("velocity", name=name, site="chassis", gear=gear, kv=gain,
                              ctrlrange=(-limit, limit), forcerange=(-force, force),
                              ctrllimited=True, forcelimited=True)
