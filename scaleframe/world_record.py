"""Which world a result belongs to: the settings that fix a simulated layout, as files record them.

A simulated world's layout is fixed by its scenario, ``world.world_seed`` and ``world.scale``
(:class:`scaleframe.interfaces.SimulatedWorldSettings`). A dataset records them in its attributes,
a bundle in ``dataset.json``, a map in its attributes, a trial spec (``trials_spec.json``) per
scenario under ``worlds``, and an evaluation's ``summary.json`` and ``table.md`` beside the rows.
A command that is given one of these files compares what the file records with the world it works
in, and refuses a file of another world in one line. A file written before it recorded its world
is still read: what it does not record is unknown, and the command says so instead of refusing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

#: what a record holds, in the order a message names them
KEYS = ("scenario", "world_seed", "scale")


@runtime_checkable
class LaidOutSettings(Protocol):
    """The fields of :class:`scaleframe.interfaces.SimulatedWorldSettings` that fix a layout,
    declared here so that reading them does not import torch."""

    world_seed: int
    scale: float


def world_layout(scenario: str, settings: Any) -> dict[str, Any] | None:
    """``{"scenario", "world_seed", "scale"}`` of a simulated world's settings; None for a world
    without a layout to compare (the real robot). Read as
    :class:`scaleframe.interfaces.SimulatedWorldSettings` is (its fields), without importing torch."""
    if not isinstance(settings, LaidOutSettings):
        return None
    return {"scenario": str(scenario), "world_seed": int(settings.world_seed), "scale": float(settings.scale)}


def recorded_layout(record: Mapping[str, Any] | None) -> dict[str, Any]:
    """The scenario, world seed and scale that ``record`` holds (only those it holds), as
    ``str``, ``int`` and ``float``."""
    record = record or {}
    out: dict[str, Any] = {}
    if record.get("scenario"):
        out["scenario"] = str(record["scenario"])
    if record.get("world_seed") is not None:
        out["world_seed"] = int(record["world_seed"])
    if record.get("scale") is not None:
        out["scale"] = float(record["scale"])
    return out


def unknown_keys(record: Mapping[str, Any]) -> list[str]:
    """Which of scenario, world seed and scale ``record`` (a :func:`recorded_layout`) lacks."""
    return [k for k in KEYS if k not in record]


def difference(recorded: Mapping[str, Any], layout: Mapping[str, Any]) -> tuple[str, Any, Any] | None:
    """The first of scenario, world seed and scale on which two records that both hold it differ,
    as (key, recorded value, layout value); None when they agree wherever both record a value."""
    for key in KEYS:
        if key in recorded and key in layout and recorded[key] != layout[key]:
            return key, recorded[key], layout[key]
    return None


def label(key: str) -> str:
    """How a message names a key: ``the scenario``, ``world.world_seed``, ``world.scale``."""
    return "the scenario" if key == "scenario" else f"world.{key}"


def show(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def fix(key: str, value: Any) -> str:
    """The option that selects ``value`` of ``key``: ``--world plaza``, ``--set world.world_seed=7``."""
    return f"--world {value}" if key == "scenario" else f"--set world.{key}={show(value)}"


def describe(record: Mapping[str, Any]) -> str:
    """``garden, world seed 0, scale 1`` (what is not recorded reads ``unknown``)."""
    scenario = record.get("scenario", "scenario unknown")
    seed = show(record["world_seed"]) if "world_seed" in record else "unknown"
    scale = show(record["scale"]) if "scale" in record else "unknown"
    return f"{scenario}, world seed {seed}, scale {scale}"


def spec_worlds(doc: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The world records of a trial spec document, per scenario (``{}`` for a spec written before
    trial specs recorded them)."""
    worlds = doc.get("worlds") if isinstance(doc, Mapping) else None
    if not isinstance(worlds, Mapping):
        return {}
    return {str(sc): recorded_layout({"scenario": sc, **(w if isinstance(w, Mapping) else {})})
            for sc, w in worlds.items()}


def spec_world_document(layouts: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """What a trial spec, summary and table record per scenario: its world seed and scale."""
    return {sc: {k: v for k, v in layout.items() if k != "scenario"} for sc, layout in layouts.items()}


def refuse_other_world(what: str, recorded: Mapping[str, Any], layout: Mapping[str, Any] | None) -> None:
    """A one-line ConfigError when ``what`` (``map maps/x.h5``) records another world than ``layout``
    (:func:`world_layout`) on a key both hold; nothing when they agree or one side is unknown."""
    from scaleframe.errors import ConfigError

    found = difference(recorded, layout or {})
    if found is not None:
        key, theirs, mine = found
        kind = what.split()[0]
        raise ConfigError(f"{what} was made with {label(key)} = {show(theirs)}, but this world has {show(mine)}; "
                          f"pass {fix(key, theirs)} or a {kind} made in this world")


def map_record(path: Any) -> dict[str, Any]:
    """The world a map file records in its attributes (``{}`` when it is not a readable map: the
    map's own loader says what is wrong with it)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return recorded_layout({k: _plain(v) for k, v in f.attrs.items() if k in KEYS})
    except (OSError, ValueError):
        return {}


def bundle_record(path: Any) -> dict[str, Any]:
    """The world a bundle folder's ``dataset.json`` records (``{}`` when it has none)."""
    import json
    from pathlib import Path

    try:
        return recorded_layout(json.loads((Path(path) / "dataset.json").read_text()))
    except (OSError, ValueError, AttributeError):
        return {}


def _plain(value: Any) -> Any:
    return value.decode() if isinstance(value, bytes) else (value.item() if hasattr(value, "item") else value)


def refuse_another_dataset_world(what: str, recorded: Mapping[str, Any], dataset: str,
                                 attrs: Mapping[str, Any]) -> None:
    """A one-line ConfigError when ``what`` (``bundle bundles/x``, ``map maps/x.h5``) records
    another world than the dataset ``dataset`` (its attributes ``attrs``) was collected in."""
    from scaleframe.errors import ConfigError

    found = difference(recorded, recorded_layout(attrs))
    if found is not None:
        key, theirs, mine = found
        raise ConfigError(f"{what} was made with {label(key)} = {show(theirs)}, but dataset {dataset} was collected "
                          f"with {show(mine)}; give a {what.split()[0]} and a dataset of the same world")
