"""Headless rendering with the cheap settings (the GL backend is chosen in ``__init__``)."""

from __future__ import annotations

import os

import mujoco
import numpy as np
from scaleframe_worlds.mujoco_scout import GL_HINT

from scaleframe.errors import ConfigError

__all__ = ["GL_HINT", "make_renderer", "render", "upload_texture"]


def make_renderer(model: mujoco.MjModel, size: int) -> mujoco.Renderer:
    """A square offscreen renderer without shadows, reflections, fog or haze."""
    try:
        renderer = mujoco.Renderer(model, size, size)
    except Exception as exc:  # the GL stack reports failures with many exception types
        raise ConfigError(f"cannot open a headless GL context with MUJOCO_GL="
                          f"{os.environ.get('MUJOCO_GL')!r} ({str(exc).strip() or type(exc).__name__}): "
                          f"{GL_HINT}") from None
    flags = renderer.scene.flags
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                 mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
        flags[flag] = 0
    return renderer


def upload_texture(renderer: mujoco.Renderer, model: mujoco.MjModel, texture_id: int) -> None:
    """Send an edited texture to the GPU (the renderer keeps its own copy from creation)."""
    # mujoco.Renderer exposes no public hook for this: use its context directly
    renderer._gl_context.make_current()
    mujoco.mjr_uploadTexture(model, renderer._mjr_context, texture_id)


def render(renderer: mujoco.Renderer, data: mujoco.MjData, camera: int,
           option: mujoco.MjvOption) -> np.ndarray:
    renderer.update_scene(data, camera=camera, scene_option=option)
    return renderer.render()
