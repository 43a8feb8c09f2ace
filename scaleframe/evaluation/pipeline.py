"""What an evaluation needs per method and scenario, made through the usual pipeline if missing:
the dataset (``collect``), the bundle (``train``) and the map (``map``).

Methods that train the same networks share a bundle: the training key is the method's choice of
encoder, value, affordance and novelty with their settings, and the training settings.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from scaleframe.config import Config, load_config
from scaleframe.plugins import ScaleframePluginManager

TRAINED_KINDS = ("encoder", "value", "affordance", "novelty")


def training_key(config: Config) -> str:
    d = config.to_dict()
    keyed = {k: d.get(k) for k in TRAINED_KINDS} | {"train": d.get("train"), "seed": d.get("seed")}
    return hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:10]


def world_tag(config: Config) -> str:
    w = config["world"]
    return f"{w.name}-seed{getattr(w.config, 'world_seed', 0)}-scale{getattr(w.config, 'scale', 1.0):g}"


def ensure_assets(pm: ScaleframePluginManager, method: str, scenario: str, overrides: list[str], cache: Path,
                  train_overrides: list[str], log: Any = print) -> tuple[Path, Path]:
    """(bundle, map) for ``method`` in ``scenario``, collecting, training and mapping what is missing."""
    from scaleframe.data import OfflineDataset
    from scaleframe.data.collect import collect, collection_world
    from scaleframe.training.driver import train

    config = load_config(pm, overrides=[*overrides, *train_overrides], selections={"method": method,
                                                                                    "world": scenario})
    tag = world_tag(config)
    data = cache / "data" / tag
    # collect() resumes: a complete dataset costs only a look at the world, an interrupted one is finished
    legacy = cache / "data" / f"{tag}.h5"
    if legacy.is_file() and not data.exists():  # a cache from before datasets were folders
        from scaleframe.data.convert import convert_single_file

        log(f"converting {legacy} to the dataset folder {data}")
        convert_single_file(legacy, data)
    log(f"dataset {data}")
    make_world, attrs = collection_world(scenario, config["world"].config.model_dump(), config.to_toml())
    collect(make_world, data, config.core.collect, config.core.seed, attrs)
    key = training_key(config)
    bundle = cache / "bundles" / f"{tag}-{key}"
    if not (bundle / "manifest.json").is_file():
        log(f"training {bundle} for {method}")
        dataset = OfflineDataset.open(data)
        train(config, dataset, bundle, resume=(bundle / "state.json").is_file(), show_progress=False)
    tmap = cache / "maps" / f"{tag}-{key}.h5"
    if not tmap.is_file():
        from scaleframe.bundle import load_bundle
        from scaleframe.navigation.topological_map import build_map

        log(f"mapping {tmap}")
        b = load_bundle(bundle, pm=pm)
        dataset = OfflineDataset.open(data, image_size=b.image_size)
        build_map(dataset, b, config.core.map, gt_pose=dataset.load_gt_pose()).save(tmap)
    return bundle, tmap
