"""scaleframe: self-correcting image-goal visual navigation (SCALE) as a plugin framework."""

from scaleframe.components import KINDS, Component, ComponentInfo, Kind
from scaleframe.errors import ScaleframeError
from scaleframe.hookspecs import hookimpl

__version__ = "0.1.0"

__all__ = ["KINDS", "Component", "ComponentInfo", "Kind", "ScaleframeError", "hookimpl"]
