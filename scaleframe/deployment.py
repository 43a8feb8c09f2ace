"""Putting a trained bundle and a map together into a navigator, as ``run`` and ``eval`` do."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from scaleframe.boundary import calling
from scaleframe.config import Config
from scaleframe.errors import ConfigError
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.plugins import ScaleframePluginManager

#: the default garden bundle and map shipped with scaleframe (if installed)
PACKAGED = Path(__file__).parent / "assets"


def default_assets(bundle: str | None, map_path: str | None) -> tuple[Path, Path]:
    """The given bundle and map, or the packaged default ones."""
    b = Path(bundle) if bundle else PACKAGED / "garden-bundle"
    m = Path(map_path) if map_path else PACKAGED / "garden-map.h5"
    if bundle is None and not b.is_dir():
        raise ConfigError("no --bundle given and no default bundle is installed; train one with "
                          "`scaleframe train` and pass --bundle")
    if map_path is None and not m.is_file():
        raise ConfigError("no --map given and no default map is installed; build one with `scaleframe map`")
    return b, m


def swap_novelty(bundle: Any, config: Config, tmap: TopologicalMap) -> str | None:
    """Use the configured novelty estimator: the bundle's own, or a fresh one fitted on the map's
    latents (frozen latents of training frames, as stage 3 uses) when another one is asked for.
    Returns a line saying what was swapped and what it was fitted on, or None."""
    if "novelty" not in config:
        return None
    wanted = config["novelty"]
    trained = bundle.config["novelty"].name if "novelty" in bundle.config else None
    if wanted.name == trained:
        return None
    estimator = config.build("novelty")
    began = time.perf_counter()
    with calling(wanted.info, "fit()"):
        estimator.fit(tmap.latents, torch.Generator().manual_seed(config.core.seed))
    bundle.replace_novelty(estimator, wanted.info)
    return (f"novelty: the bundle was trained with {trained!r}; {wanted.name!r} was fitted now on the map's "
            f"{tmap.num_nodes} node latents (frozen latents of training frames) in "
            f"{time.perf_counter() - began:.1f} s")


def build_navigator(config: Config, bundle_path: Path, map_path: Path, pm: ScaleframePluginManager,
                    say: Callable[[str], None] | None = None) -> tuple[Navigator, Any, TopologicalMap]:
    """The navigator of ``config`` on this bundle and map; ``say`` hears what was changed on the
    way (a novelty estimator fitted in place of the bundle's)."""
    from scaleframe.bundle import load_bundle

    bundle = load_bundle(bundle_path, pm=pm)
    tmap = TopologicalMap.load(map_path)
    if tmap.latents.shape[1] != bundle.latent_dim:
        raise ConfigError(f"map {map_path} holds {tmap.latents.shape[1]}-d latents but the bundle makes "
                          f"{bundle.latent_dim}-d ones; build the map with this bundle (scaleframe map)")
    note = swap_novelty(bundle, config, tmap)
    if note and say is not None:
        say(note)
    method = config["method"].config if "method" in config else None
    recovery = None
    if config.core.recovery.enabled and (method is None or method.recovery):
        planner = config.build("planner")
        keep = bool(pm.hook.scaleframe_plan_chosen.get_hookimpls())
        recovery = Recovery(bundle, planner, config.core.recovery, config.core.navigation.v_loc,
                            use_novelty=method is None or method.novelty_cost, keep_candidates=keep,
                            planner_info=config["planner"].info)
    return Navigator(bundle, tmap, config.core.navigation, recovery), bundle, tmap


def _plain(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else value


def check_assets_agree(world_name: str, world_config: Any, bundle_path: Path, map_path: Path) -> None:
    """Refuse, in one line, a bundle, map and world that were not made for each other.

    Compared where both sides record it: the map's scenario, world seed and world scale against the
    simulated world's (a map built at ``world.scale = 0.2`` in the full-size garden would route
    through walls), and the frame size of the bundle, the map's node frames and the world. Reads
    only attributes, so it is cheap enough to run before anything else.
    """
    import json

    import h5py

    bundle_info = Path(bundle_path) / "dataset.json"
    recorded = json.loads(bundle_info.read_text()) if bundle_info.is_file() else {}
    size = recorded.get("image_size")
    bundle_size = int(size[0]) if isinstance(size, list) else (int(size) if size else None)
    if not Path(map_path).is_file() or not h5py.is_hdf5(map_path):
        return  # TopologicalMap.load says what is wrong with the file
    with h5py.File(map_path, "r") as f:
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
        attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in attrs.items()}
        map_size = int(f["rgb"].shape[1]) if "rgb" in f else None
    world_size = getattr(world_config, "image_size", None)
    simulated = hasattr(world_config, "world_seed")  # a real robot's world has no layout to compare
    for what, path, made in (("map", map_path, attrs), ("bundle", bundle_path, recorded)) if simulated else ():
        checks: list[tuple[str, Any, Any, str]] = []
        if made.get("scenario"):
            checks.append(("the scenario", str(made["scenario"]), world_name, f"--world {made['scenario']}"))
        for key in ("world_seed", "scale"):
            if made.get(key) is not None:
                theirs = float(made[key]) if key == "scale" else int(made[key])
                checks.append((f"world.{key}", theirs, getattr(world_config, key), f"--set world.{key}={theirs}"))
        for label, theirs, mine, fix in checks:
            if theirs != mine:
                raise ConfigError(f"{what} {path} was made with {label} = {_show(theirs)}, but this world has "
                                  f"{_show(mine)}; pass {fix} or a {what} made in this world")
    sizes = {"bundle": bundle_size, "map": map_size, "world": world_size}
    known = {k: v for k, v in sizes.items() if v is not None}
    if len(set(known.values())) > 1:
        shown = ", ".join(f"{k} {v}x{v}" for k, v in known.items())
        raise ConfigError(f"frame sizes differ ({shown}): bundle {bundle_path}, map {map_path} and the world must "
                          f"see the same frames; set world.image_size or use a bundle and map made together")


def _show(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)
