"""scaleframe: self-correcting image-goal visual navigation (SCALE) as a plugin framework."""

from scaleframe.components import KINDS, Component, ComponentInfo, Kind
from scaleframe.errors import ScaleframeError
from scaleframe.hookspecs import hookimpl

__version__ = "0.1.0"

__all__ = ["KINDS", "Component", "ComponentInfo", "Kind", "ScaleframeError", "hookimpl", "load_bundle"]


def __getattr__(name: str):  # noqa: ANN202 - lazy, so `import scaleframe` does not import torch
    if name == "load_bundle":
        from scaleframe.bundle import load_bundle

        return load_bundle
    raise AttributeError(f"module 'scaleframe' has no attribute {name!r}")
