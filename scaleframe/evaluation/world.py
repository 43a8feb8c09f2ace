"""The world an evaluation judges trials in, built through the component registry.

An evaluation (``eval``, ``ablate``), its diagnostics and the visualizer's demo read a world only
through :class:`scaleframe.interfaces.EvaluationWorld`: ground-truth pose, goal and its radius,
the sampled route, the path network, rendering at a pose, unseen-condition frames. A world that is
not simulated (the real robot) implements only :class:`scaleframe.interfaces.World`: ``run``
drives it, an evaluation refuses it in one line, before building it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import ValidationError

from scaleframe.errors import ConfigError, PluginError
from scaleframe.interfaces import EvaluationWorld, SimulatedWorldSettings


def check_simulated(name: str, settings: Any) -> None:
    """Refuse a world whose settings do not fix a simulated layout (the real robot), unbuilt."""
    if not isinstance(settings, SimulatedWorldSettings):
        raise ConfigError(f"world {name!r} is not simulated: an evaluation needs the ground truth of a simulated "
                          "world (scaleframe.interfaces.EvaluationWorld); drive it with `scaleframe run`")


def evaluation_world(world: Any, name: str) -> EvaluationWorld:
    """``world`` as an :class:`EvaluationWorld`, or a ConfigError naming what it lacks."""
    if not isinstance(world, EvaluationWorld):
        raise ConfigError(f"world {name!r} is not an evaluation world (scaleframe.interfaces.EvaluationWorld: "
                          "ground-truth pose, goal, goal_radius, route, grid, render_at, unseen_condition_frames); "
                          "an evaluation needs a simulated world")
    return world


def world_config(pm: Any, name: str, settings: Mapping[str, Any]) -> tuple[Any, Any]:
    """(ComponentInfo, validated settings) of the world component ``name`` with ``settings`` (its
    defaults for the rest); a ConfigError naming the world otherwise."""
    try:
        info = pm.get("world", name)
    except PluginError as exc:
        raise ConfigError(f"world {name!r}: {exc}") from None
    try:
        return info, info.component.config(**settings)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(f"world {name!r}: setting {'.'.join(map(str, err['loc']))}: {err['msg'].lower()}") from None


def build_world(pm: Any, name: str, settings: Mapping[str, Any]) -> Any:
    """The world component ``name`` with ``settings`` (its defaults for the rest)."""
    info, config = world_config(pm, name, settings)
    return info.build(config)


def dataset_world_config(attrs: Mapping[str, Any], pm: Any, **settings: Any) -> tuple[str, Any, Any]:
    """(name, ComponentInfo, settings) of the simulated world a dataset was collected in: its
    scenario, world seed and scale from the dataset's attributes, plus ``settings``; a
    ConfigError when that world is unknown or not simulated."""
    name = str(attrs.get("scenario", "garden"))
    info, defaults = world_config(pm, name, {})
    check_simulated(name, defaults)
    layout = {"world_seed": int(attrs.get("world_seed", 0)), "scale": float(attrs.get("scale", 1.0))}
    info, config = world_config(pm, name, {**layout, **settings})
    return name, info, config


def dataset_world(attrs: Mapping[str, Any], image_size: int, pm: Any = None) -> EvaluationWorld:
    """The simulated world a dataset was collected in: its scenario, world seed and scale from the
    dataset's attributes, frames of ``image_size``."""
    from scaleframe.plugins import get_plugin_manager

    pm = pm or get_plugin_manager()
    name, info, config = dataset_world_config(attrs, pm, image_size=int(image_size))
    world = info.build(config)
    try:
        return evaluation_world(world, name)
    except ConfigError:
        world.close()
        raise
