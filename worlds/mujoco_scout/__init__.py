"""The simulated Scout mini in three procedural scenarios (garden, office park, plaza).

Importing the package registers the gymnasium ids ``scaleframe/ScoutMini-Garden-v0``,
``scaleframe/ScoutMini-OfficePark-v0`` and ``scaleframe/ScoutMini-Plaza-v0`` and picks the
headless GL backend; nothing is compiled until an environment is made.
"""

from __future__ import annotations

import ctypes
import os

import gymnasium


def choose_gl_backend() -> str:
    """Set ``MUJOCO_GL`` to ``egl``, or ``osmesa`` where EGL is missing; keeps a user's choice.

    MuJoCo reads the variable when it is first imported, so this runs before any import of it.
    """
    if "MUJOCO_GL" not in os.environ:
        try:
            ctypes.CDLL("libEGL.so.1")
            os.environ["MUJOCO_GL"] = "egl"
        except OSError:
            os.environ["MUJOCO_GL"] = "osmesa"
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return os.environ["MUJOCO_GL"]


choose_gl_backend()

ENV_IDS: dict[str, str] = {
    "garden": "scaleframe/ScoutMini-Garden-v0",
    "office_park": "scaleframe/ScoutMini-OfficePark-v0",
    "plaza": "scaleframe/ScoutMini-Plaza-v0",
}

for _scenario, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="scaleframe_worlds.mujoco_scout.env:ScoutMiniEnv",
                           kwargs={"scenario": _scenario})
