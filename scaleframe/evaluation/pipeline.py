"""What an evaluation needs per method and scenario, made through the usual pipeline if missing:
the dataset (``collect``), the bundle (``train``) and the map (``map``).

Methods that train the same networks share a bundle: the training key is the method's choice of
component for every kind that keeps weights (:func:`scaleframe.kinds.weighted_kinds`) with its
settings, and the training settings.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scaleframe.config import Config, load_config
from scaleframe.evaluation.world import check_simulated
from scaleframe.interfaces import FitSettings
from scaleframe.kinds import weighted_kinds
from scaleframe.plugins import ScaleframePluginManager


def training_key(config: Config) -> str:
    """A digest of what training reads: the components that keep weights, the training settings, the seed."""
    d = config.to_dict()
    keyed = {k: d.get(k) for k in weighted_kinds()} | {"train": d.get("train"), "seed": d.get("seed")}
    return hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:10]


def world_tag(config: Config) -> str:
    """The name of a simulated world's layout in the cache (its scenario, world seed and scale)."""
    w = config["world"]
    check_simulated(w.name, w.config)
    return f"{w.name}-seed{w.config.world_seed}-scale{w.config.scale:g}"


def asset_paths(config: Config, cache: Path) -> tuple[Path, Path, Path]:
    """(dataset folder, bundle folder, map file) of ``config``'s method and world in ``cache``:
    one dataset per world layout, one bundle and map per training key."""
    tag, key = world_tag(config), training_key(config)
    return cache / "data" / tag, cache / "bundles" / f"{tag}-{key}", cache / "maps" / f"{tag}-{key}.h5"


#: wall-clock of collection per simulated minute and worker, measured here (results/NOTEBOOK.md: the
#: garden's 105 minutes in 81 s with 2 workers, the plaza's in 170 s with 1)
COLLECT_S_PER_SIM_MINUTE = 1.6
#: mapping: about 35 s for the garden's 31,571 frames (results/NOTEBOOK.md)
MAP_S_PER_FRAME = 35.0 / 31571
#: training rates where the shipped bundle records none (updates/s at batch 64, one thread)
DEFAULT_RATES = {"stage1": 4.6, "stage2": 40.0, "stage3": 147.0}


@dataclass(frozen=True)
class PlannedStep:
    """One asset an evaluation will make before its trials, with a wall-clock estimate."""

    what: str  # "collect", "train" or "map"
    path: Path
    seconds: float
    detail: str


def _training_rates() -> dict[str, float]:
    """Updates per second of each stage, as measured when the shipped garden bundle was trained."""
    from scaleframe.deployment import PACKAGED

    metrics = PACKAGED / "garden-bundle" / "metrics.json"
    try:
        timings = json.loads(metrics.read_text())["timings"]
        return {k: float(timings[k]["steps_per_s"]) for k in DEFAULT_RATES}
    except (OSError, KeyError, TypeError, ValueError):
        return dict(DEFAULT_RATES)


def plan_assets(pm: ScaleframePluginManager, method: str, scenario: str, overrides: list[str], cache: Path,
                train_overrides: list[str]) -> list[PlannedStep]:
    """What :func:`ensure_assets` would make for ``method`` in ``scenario``, and about how long each
    takes on this machine (from the measured rates above; SCALE's rates, so a method that trains a
    conv encoder end to end, ReViND, takes longer than said)."""
    config = load_config(pm, overrides=[*overrides, *train_overrides], selections={"method": method,
                                                                                    "world": scenario})
    data, bundle, tmap = asset_paths(config, cache)
    cc, tc = config.core.collect, config.core.train
    steps = []
    if not (data / "attrs.json").is_file():
        steps.append(PlannedStep("collect", data, cc.minutes * COLLECT_S_PER_SIM_MINUTE / cc.workers,
                                 f"{cc.minutes:g} simulated minutes, {cc.workers} worker(s)"))
    if not (bundle / "manifest.json").is_file():
        rates, per_batch = _training_rates(), tc.batch_size / 64
        novelty = config["novelty"].config if "novelty" in config else None
        novelty_steps = float(novelty.steps) if isinstance(novelty, FitSettings) else 0.0
        seconds = (tc.stage1_steps / rates["stage1"] + tc.stage2_steps / rates["stage2"]) * per_batch + \
            novelty_steps / rates["stage3"]
        steps.append(PlannedStep("train", bundle, seconds, f"{method}: {tc.stage1_steps} + {tc.stage2_steps} "
                                                          "updates"))
    if not tmap.is_file():
        rate = float(config["world"].config.control_rate_hz)  # a simulated world's (world_tag checked)
        steps.append(PlannedStep("map", tmap, cc.minutes * 60 * rate * MAP_S_PER_FRAME, f"for {method}"))
    return steps


def planned_assets(pm: ScaleframePluginManager, methods: list[str], scenarios: list[str], bundles: dict[str, str],
                   maps: dict[str, str], overrides: list[str], cache: Path, train_overrides: list[str],
                   components: dict[str, str] | None = None) -> list[PlannedStep]:
    """Every asset an evaluation of ``methods`` (or labels: ``components`` maps a label to its
    method) in ``scenarios`` makes first, once each (methods that train the same networks share
    them), leaving out what ``bundles`` and ``maps`` give."""
    planned: dict[Path, PlannedStep] = {}
    for m in methods:
        if m in bundles and m in maps:
            continue
        for sc in scenarios:
            for step in plan_assets(pm, (components or {}).get(m, m), sc, overrides, cache, train_overrides):
                skip = (step.what in ("train", "collect") and m in bundles) or (step.what == "map" and m in maps)
                if not skip:
                    planned.setdefault(step.path, step)
    return list(planned.values())


def _collect(config: Config, scenario: str, data: Path, log: Any) -> None:
    """Collect ``data`` for ``config``'s world; collect() resumes, so a complete dataset costs only a
    look at the world and an interrupted one is finished."""
    from scaleframe.data.collect import collect, collection_world

    legacy = data.with_name(f"{data.name}.h5")
    if legacy.is_file() and not data.exists():  # a cache from before datasets were folders
        from scaleframe.data.convert import convert_single_file

        log(f"converting {legacy} to the dataset folder {data}")
        convert_single_file(legacy, data)
    log(f"dataset {data}")
    world = collection_world(scenario, config["world"].config.model_dump(), config.to_toml())
    collect(world, data, config.core.collect, config.core.seed)


def ensure_dataset(pm: ScaleframePluginManager, scenario: str, overrides: list[str], cache: Path,
                   log: Any = print) -> Path:
    """The evaluation's own dataset of ``scenario`` in ``cache`` (the one its methods train on),
    collected if missing."""
    config = load_config(pm, overrides=list(overrides), selections={"world": scenario})
    data = cache / "data" / world_tag(config)
    _collect(config, scenario, data, log)
    return data


def ensure_assets(pm: ScaleframePluginManager, method: str, scenario: str, overrides: list[str], cache: Path,
                  train_overrides: list[str], log: Any = print) -> tuple[Path, Path]:
    """(bundle, map) for ``method`` in ``scenario``, collecting, training and mapping what is missing."""
    from scaleframe.data import OfflineDataset
    from scaleframe.training.driver import train

    config = load_config(pm, overrides=[*overrides, *train_overrides], selections={"method": method,
                                                                                    "world": scenario})
    data, bundle, tmap = asset_paths(config, cache)
    _collect(config, scenario, data, log)
    if not (bundle / "manifest.json").is_file():
        log(f"training {bundle} for {method}")
        dataset = OfflineDataset.open(data)
        train(config, dataset, bundle, resume=(bundle / "state.json").is_file(), show_progress=False)
    if not tmap.is_file():
        from scaleframe.bundle import load_bundle
        from scaleframe.navigation.topological_map import build_map

        log(f"mapping {tmap}")
        b = load_bundle(bundle, pm=pm)
        dataset = OfflineDataset.open(data, image_size=b.image_size)
        build_map(dataset, b, config.core.map, gt_pose=dataset.load_gt_pose()).save(tmap)
    return bundle, tmap
