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

#: how to get a headless GL stack, said whenever one cannot be opened
GL_HINT = ("headless rendering needs Mesa's EGL: `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri` "
           "(Debian/Ubuntu) and MUJOCO_GL=egl, or OSMesa (`apt-get install libosmesa6`) and MUJOCO_GL=osmesa")

#: the library each headless backend loads first
GL_LIBRARIES = {"egl": ("EGL", "libEGL.so.1"), "osmesa": ("OSMesa", "libOSMesa.so.8")}


def check_gl_library() -> None:
    """ConfigError (one line naming the packages to install) when the library of the chosen
    backend (``MUJOCO_GL``) cannot be found: checked before a world is built, without importing
    MuJoCo. A library that loads but cannot open a context is reported when the renderer is made."""
    import ctypes.util

    from scaleframe.errors import ConfigError

    backend = os.environ.get("MUJOCO_GL", "")
    if backend not in GL_LIBRARIES:  # glfw (a display), or a value MuJoCo itself refuses
        return
    name, soname = GL_LIBRARIES[backend]
    if ctypes.util.find_library(name):
        return
    try:
        ctypes.CDLL(soname)
    except OSError:
        raise ConfigError(f"MUJOCO_GL={backend}: the library {soname} is not installed; {GL_HINT}") from None

ENV_IDS: dict[str, str] = {
    "garden": "scaleframe/ScoutMini-Garden-v0",
    "office_park": "scaleframe/ScoutMini-OfficePark-v0",
    "plaza": "scaleframe/ScoutMini-Plaza-v0",
}

for _scenario, _id in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="scaleframe_worlds.mujoco_scout.env:ScoutMiniEnv",
                           kwargs={"scenario": _scenario})
