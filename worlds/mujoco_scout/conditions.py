"""Conditions a reset can change without recompiling: lighting presets, slip and noise.

Lighting edits the compiled model in place (light direction and colours, headlight, sky
texture), so the same model serves every preset; ``mj_forward`` afterwards moves the light in
the data and the renderer picks the new values up on its next frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scaleframe_worlds.mujoco_scout.config import LIGHTINGS

from scaleframe.errors import ConfigError


@dataclass(frozen=True)
class LightingPreset:
    """The sun (a directional light), the camera headlight and the sky of one time of day."""

    sun_dir: tuple[float, float, float]  # direction the light travels, world frame
    sun_diffuse: tuple[float, float, float]
    sun_ambient: tuple[float, float, float]
    headlight: float  # grey level of the headlight's ambient and diffuse
    sky_top: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]


PRESETS: dict[str, LightingPreset] = {
    # low sun from the east, warm
    "morning": LightingPreset((-0.8, 0.2, -0.35), (0.85, 0.72, 0.55), (0.28, 0.26, 0.24), 0.2,
                              (0.55, 0.7, 0.9), (0.98, 0.85, 0.7)),
    # the data's other half: high-ish sun from the south-west, neutral
    "afternoon": LightingPreset((0.5, 0.4, -0.75), (0.8, 0.78, 0.72), (0.3, 0.3, 0.3), 0.25,
                                (0.45, 0.65, 0.9), (0.95, 0.95, 1.0)),
    # evaluation: overhead sun, bright, flat
    "noon": LightingPreset((0.05, 0.05, -1.0), (0.95, 0.95, 0.92), (0.38, 0.38, 0.38), 0.3,
                           (0.35, 0.6, 0.95), (0.9, 0.95, 1.0)),
    # evaluation: sun on the western horizon, dim and orange
    "dusk": LightingPreset((0.9, -0.1, -0.15), (0.55, 0.3, 0.15), (0.1, 0.08, 0.1), 0.08,
                           (0.15, 0.12, 0.3), (0.85, 0.45, 0.25)),
    # evaluation: no sun to speak of, grey diffuse light
    "overcast": LightingPreset((0.0, 0.0, -1.0), (0.35, 0.35, 0.37), (0.45, 0.45, 0.47), 0.2,
                               (0.6, 0.62, 0.65), (0.78, 0.79, 0.8)),
}
assert tuple(PRESETS) == LIGHTINGS


def check_lighting(name: object) -> str:
    if name not in PRESETS:
        raise ConfigError(f"lighting {name!r} is not a preset; use one of {', '.join(LIGHTINGS)}")
    return str(name)


def apply_lighting(model: mujoco.MjModel, name: str, sky: SkyTexture | None = None) -> None:
    """Set the preset ``name`` on ``model`` in place (and repaint ``sky`` when given)."""
    p = PRESETS[check_lighting(name)]
    sun = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, "sun")
    d = np.asarray(p.sun_dir, dtype=np.float64)
    model.light_dir[sun] = d / np.linalg.norm(d)
    model.light_diffuse[sun] = p.sun_diffuse
    model.light_ambient[sun] = p.sun_ambient
    model.vis.headlight.ambient[:] = p.headlight
    model.vis.headlight.diffuse[:] = p.headlight
    if sky is not None:
        sky.paint(model, p.sky_top, p.sky_horizon)


class SkyTexture:
    """The compiled skybox gradient, remembered so a preset can recolour it.

    Each texel's place along the compiled gradient (0 at the top colour, 1 at the horizon) is
    kept; a preset paints its own two colours along the same places, whatever the face layout.
    """

    def __init__(self, model: mujoco.MjModel, top: tuple, horizon: tuple) -> None:
        self.id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, "sky")
        adr, nc = int(model.tex_adr[self.id]), int(model.tex_nchannel[self.id])
        n = int(model.tex_width[self.id]) * int(model.tex_height[self.id])
        self.slice, self.nc = slice(adr, adr + n * nc), nc
        texels = model.tex_data[self.slice].reshape(n, nc)[:, :3].astype(np.float64) / 255
        a, b = np.asarray(top), np.asarray(horizon)
        self.t = np.clip((texels - a) @ (b - a) / float((b - a) @ (b - a)), 0, 1)[:, None]

    def paint(self, model: mujoco.MjModel, top: tuple, horizon: tuple) -> None:
        rgb = np.asarray(top) * (1 - self.t) + np.asarray(horizon) * self.t
        data = np.full((len(self.t), self.nc), 255, np.uint8)
        data[:, :3] = np.clip(rgb * 255 + 0.5, 0, 255).astype(np.uint8)
        model.tex_data[self.slice] = data.reshape(-1)


@dataclass(frozen=True)
class Drive:
    """Slip and actuator noise of one episode: strengths in [0, 1] (0 = ideal)."""

    slip: float = 0.0
    actuator_noise: float = 0.0
    odom_noise: float = 0.0

    def __post_init__(self) -> None:
        for name in ("slip", "actuator_noise", "odom_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= float(value) <= 1.0):
                raise ConfigError(f"{name} = {value!r} must be a number in [0, 1]; "
                                  f"0 disables it")

    def wheel_speeds(self, v: float, w: float, rng: np.random.Generator) -> tuple[float, float]:
        """What the wheels do for a command: (v, w) with actuator noise, relative to the command."""
        if self.actuator_noise:
            v *= 1.0 + self.actuator_noise * rng.standard_normal()
            w *= 1.0 + self.actuator_noise * rng.standard_normal()
        return v, w

    def body_motion(self, v: float, w: float, rng: np.random.Generator
                    ) -> tuple[float, float, float]:
        """What the chassis does for wheel motion (v, w): forward, lateral (m/s), yaw (rad/s).

        Slip loses up to ``slip`` of the forward speed and twice that of the turn rate (skid
        steering scrubs when it turns), and pushes the base sideways on a turn.
        """
        if not self.slip:
            return v, 0.0, w
        s = self.slip
        forward = v * (1.0 - s * rng.uniform(0.0, 1.0))
        turn = w * (1.0 - min(1.0, 2.0 * s * rng.uniform(0.0, 1.0)))
        lateral = 0.3 * s * v * w * rng.uniform(0.0, 1.0) * np.sign(rng.standard_normal())
        return forward, float(lateral), turn
