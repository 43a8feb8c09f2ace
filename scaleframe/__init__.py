"""scaleframe: self-correcting image-goal visual navigation (SCALE) as a plugin framework."""

from scaleframe.components import Component, ComponentInfo, Kind
from scaleframe.errors import ScaleframeError
from scaleframe.hookspecs import hookimpl
from scaleframe.kinds import ComponentKind, declare_kind, kind_names

__version__ = "0.1.0"


def _register_gymnasium_ids() -> None:
    """``import scaleframe`` is enough for ``gymnasium.make("scaleframe/ScoutMini-Garden-v0")``
    (and ``gymnasium.register_envs(scaleframe)`` works as gymnasium's docs show): importing the
    simulated world's package registers its ids; MuJoCo itself is imported only when an
    environment is made."""
    try:
        import scaleframe_worlds.mujoco_scout  # noqa: F401 - registers the gymnasium ids
    except ImportError:  # installed without the simulated world
        pass


_register_gymnasium_ids()

__all__ = ["Component", "ComponentInfo", "ComponentKind", "Kind", "ScaleframeError", "declare_kind", "hookimpl",
           "kind_names", "load_bundle"]


def __getattr__(name: str):  # noqa: ANN202 - lazy, so `import scaleframe` does not import torch
    if name == "load_bundle":
        from scaleframe.bundle import load_bundle

        return load_bundle
    raise AttributeError(f"module 'scaleframe' has no attribute {name!r}")
