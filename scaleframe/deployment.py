"""Putting a trained bundle and a map together into a navigator, as ``run`` and ``eval`` do."""

from __future__ import annotations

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


def swap_novelty(bundle: Any, config: Config, tmap: TopologicalMap) -> None:
    """Use the configured novelty estimator: the bundle's own, or a fresh one fitted on the map's
    latents (frozen latents of training frames, as stage 3 uses) when another one is asked for."""
    if "novelty" not in config:
        return
    wanted = config["novelty"]
    trained = bundle.config["novelty"].name if "novelty" in bundle.config else None
    if wanted.name == trained:
        return
    estimator = config.build("novelty")
    with calling(wanted.info, "fit()"):
        estimator.fit(tmap.latents, torch.Generator().manual_seed(config.core.seed))
    bundle.replace_novelty(estimator, wanted.info)


def build_navigator(config: Config, bundle_path: Path, map_path: Path, pm: ScaleframePluginManager
                    ) -> tuple[Navigator, Any, TopologicalMap]:
    from scaleframe.bundle import load_bundle

    bundle = load_bundle(bundle_path, pm=pm)
    tmap = TopologicalMap.load(map_path)
    if tmap.latents.shape[1] != bundle.latent_dim:
        raise ConfigError(f"map {map_path} holds {tmap.latents.shape[1]}-d latents but the bundle makes "
                          f"{bundle.latent_dim}-d ones; build the map with this bundle (scaleframe map)")
    swap_novelty(bundle, config, tmap)
    method = config["method"].config if "method" in config else None
    recovery = None
    if config.core.recovery.enabled and (method is None or method.recovery):
        planner = config.build("planner")
        keep = bool(pm.hook.scaleframe_plan_chosen.get_hookimpls())
        recovery = Recovery(bundle, planner, config.core.recovery, config.core.navigation.v_loc,
                            use_novelty=method is None or method.novelty_cost, keep_candidates=keep,
                            planner_info=config["planner"].info)
    return Navigator(bundle, tmap, config.core.navigation, recovery), bundle, tmap
