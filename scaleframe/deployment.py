"""Deployment: a trained bundle and a map put together into a navigator, in a world, for a goal.

``run`` and ``eval`` both build their navigator here (:func:`build_navigator`); ``run``'s trial
(where it starts, what it drives to, under which conditions) is set up by :func:`reset_options`
and written down by :func:`run_document`. The navigator reads the bundle only through
:class:`scaleframe.interfaces.DeployedModel`; the world is any
:class:`scaleframe.interfaces.World`, and a simulated one can also render the goal.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scaleframe.boundary import calling
from scaleframe.components import runtime_fields
from scaleframe.config import Config, Selection
from scaleframe.errors import ConfigError, one_line, read_json_object
from scaleframe.interfaces import (
    DeployedModel,
    EvaluationWorld,
    FrameSettings,
    SimulatedWorld,
    SimulatedWorldSettings,
    World,
)
from scaleframe.navigation.navigator import Navigator
from scaleframe.navigation.recovery import Recovery
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.navigation.trial import TrialResult
from scaleframe.plugins import ScaleframePluginManager

Pose = tuple[float, float, float]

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
    note = (f"novelty: the bundle was trained with {trained!r}; {wanted.name!r} was fitted now on the map's "
            f"{tmap.num_nodes} node latents (frozen latents of training frames) in "
            f"{time.perf_counter() - began:.1f} s")
    from scaleframe.navigation.recovery import novelty_scale_warning

    with torch.no_grad(), calling(wanted.info, "novelty()"):  # its scale enters the recovery cost as it is
        familiar = estimator.novelty(tmap.latents[:: max(1, tmap.num_nodes // 2000)])
    warning = novelty_scale_warning(wanted.name, familiar, config.core.recovery.weight_novelty)
    return note if warning is None else f"{note}\n{warning}"


def deployed_controller(bundle: Any, config: Config) -> tuple[Any, str | None]:
    """The configured controller: the bundle's own when it was trained with it (stage 4), or a
    fresh one when it has no weights (the value function's policy); with a line saying which.
    A controller with weights the bundle does not hold is refused in one line naming the fix."""
    wanted = config["controller"]
    trained = bundle.config["controller"].name if bundle.controller is not None else None
    if wanted.name == trained:
        # how it drives is the run's to set (the fields its config names ``runtime_fields``); what
        # it learned, and how, is the bundle's
        own = bundle.config["controller"].config
        runtime = [f for f in runtime_fields(type(own)) if f in type(own).model_fields]
        if not runtime:
            return bundle.controller, None
        merged = own.model_copy(update={f: getattr(wanted.config, f) for f in runtime})
        controller = wanted.info.build(type(own).model_validate(merged.model_dump()))
        controller.load_state_dict(bundle.controller.state_dict())
        if hasattr(controller, "eval"):
            controller.eval()
        return controller, None
    controller = config.build("controller")
    if controller.state_dict():
        where = bundle.path if bundle.path is not None else "the bundle"
        holds = f"holds the {trained!r} controller" if trained else "was trained before stage 4 (no controller)"
        raise ConfigError(f"controller {wanted.name!r} needs trained weights and {where} {holds}; add it with "
                          f"`scaleframe train --stage 4 --resume --dataset DATA --out {where}` (the bundle's "
                          f"own data), or pick a controller without weights (--controller policy)")
    note = None if trained is None else f"controller: {wanted.name!r} in place of the bundle's {trained!r}"
    return controller, note


def build_navigator(config: Config, bundle_path: Path, map_path: Path, pm: ScaleframePluginManager,
                    say: Callable[[str], None] | None = None, world: Any = None, world_name: str = "world",
                    progress: Callable[[str], None] | None = None, keep_precomputed: bool = False
                    ) -> tuple[Navigator, Any, TopologicalMap]:
    """The navigator of ``config`` on this bundle and map; ``say`` hears what was changed on the
    way (a novelty estimator fitted in place of the bundle's), ``progress`` what is being loaded
    and computed, and how long it took. ``keep_precomputed``: what the navigator derives from the map and the
    bundle is kept for the next run (:mod:`scaleframe.navigation.precomputed`). A diagnostic
    method (``oracle-*``, :mod:`scaleframe.evaluation.oracles`) reads the ground truth of
    ``world``, which it needs."""
    from scaleframe.bundle import load_bundle
    from scaleframe.evaluation.oracles import diagnostic_settings, ground_truth_world, oracle_navigator

    diagnostic = diagnostic_settings(config)
    if diagnostic is not None:  # refused before the bundle and map are read
        ground_truth_world(world, world_name, config["method"].name, diagnostic.diagnostic)
    began = time.process_time()
    bundle = load_bundle(bundle_path, pm=pm)
    if progress is not None:
        progress(f"bundle {bundle_path}: loaded ({time.process_time() - began:.1f} s of CPU)")
    began = time.process_time()
    try:
        tmap = TopologicalMap.load(map_path)
    except (OSError, KeyError, RuntimeError) as exc:  # h5py's errors on a torn file
        raise damaged_map(map_path, exc) from None
    if progress is not None:
        progress(f"map {map_path}: {tmap.num_nodes} nodes, {len(tmap.edges)} edges "
                 f"({time.process_time() - began:.1f} s of CPU)")
    if tmap.latents.shape[1] != bundle.latent_dim:
        raise ConfigError(f"map {map_path} holds {tmap.latents.shape[1]}-d latents but the bundle makes "
                          f"{bundle.latent_dim}-d ones; build the map with this bundle (scaleframe map)")
    note = swap_novelty(bundle, config, tmap)
    if note and say is not None:
        say(note)
    recovery = None
    if config.core.recovery.enabled:  # the one switch: a method without recovery has set it off
        planner = config.build("planner")
        keep = bool(pm.hook.scaleframe_plan_chosen.get_hookimpls())
        recovery = Recovery(bundle, planner, config.core.recovery, config.core.navigation.v_loc,
                            keep_candidates=keep, planner_info=config["planner"].info)
    controller, note = deployed_controller(bundle, config)
    if note and say is not None:
        say(note)
    if diagnostic is not None:
        return oracle_navigator(diagnostic, config["method"].name, bundle, tmap, config.core.navigation, recovery,
                                world, world_name, str(map_path), controller), bundle, tmap
    from scaleframe.navigation.precomputed import Precomputed

    precomputed = Precomputed.for_map(map_path, progress) if keep_precomputed else None
    return Navigator(bundle, tmap, config.core.navigation, recovery, controller, precomputed), bundle, tmap


def check_frame_size(world: World, world_name: str, model: DeployedModel) -> None:
    """The world must render the frames the model was trained on."""
    size = int(world.observation_space["rgb"].shape[0])
    if size != model.image_size:
        raise ConfigError(f"world {world_name!r} renders {size}x{size} but the bundle was trained on "
                          f"{model.image_size}x{model.image_size}; set world.image_size={model.image_size}")


@dataclass(frozen=True)
class TrialRequest:
    """What one ``run`` asks for. The goal: a pose (rendered by a simulated world), an image, or a
    start and goal sampled on the paths in a difficulty band (easy by default); the start: a pose,
    the world's own sample, or off the paths. The conditions apply to a simulated world."""

    start: Pose | None = None
    start_off_path: bool = False
    goal: Pose | None = None
    goal_rgb: np.ndarray | None = None  # uint8 [S, S, 3]
    difficulty: str | None = None
    lighting: str | None = None
    slip: float | None = None
    obstacles: int = 0


def reset_options(world: World, world_name: str, request: TrialRequest, seed: int, config: Config
                  ) -> dict[str, Any]:
    """The world's reset options for ``request``. A start off the paths with a sampled goal is the
    evaluation's "active initialization": the route's goal, a start beside the route's start."""
    options: dict[str, Any] = {}
    if request.lighting:
        options["lighting"] = request.lighting
    if request.slip is not None:
        options["slip"] = request.slip
    if request.start:
        options["start"] = request.start
    elif request.start_off_path:
        options["start_off_path"] = True
    if request.goal_rgb is None and not isinstance(world, SimulatedWorld):
        raise ConfigError(f"world {world_name!r} cannot render a goal pose; give the goal as --goal-image PNG")
    if request.goal:
        options["goal"] = request.goal
    elif request.goal_rgb is not None:
        pass
    elif "start" in options:
        raise ConfigError("--start needs a goal: give --goal x,y,yaw or --goal-image")
    else:
        difficulty = request.difficulty or "easy"
        if options.pop("start_off_path", False):
            from scaleframe.evaluation.trials import pose_beside
            from scaleframe.evaluation.world import evaluation_world

            sim = evaluation_world(world, world_name)
            sim.reset(seed=seed, options={"difficulty": difficulty})
            assert sim.route is not None, "a reset with a difficulty samples a route"
            options["goal"] = tuple(sim.route.goal)
            lo, hi = config.core.eval.active_init_offset_m
            options["start"] = pose_beside(sim, tuple(sim.route.start), lo, hi, np.random.default_rng([seed, 1]))
        else:
            options["difficulty"] = difficulty
    if request.obstacles:
        options["obstacles"] = request.obstacles
    if isinstance(world, EvaluationWorld):  # the world's own time limit is the trial's
        options["max_steps"] = config.core.navigation.max_steps
    return options


def run_document(world_sel: Selection, world: World, bundle_path: Path, map_path: Path, options: dict[str, Any],
                 result: TrialResult) -> dict[str, Any]:
    """What ``run --out`` writes: the world's settings, the assets, the trial and every step
    (``scaleframe viz replay`` reads it back)."""
    goal = world.goal if isinstance(world, EvaluationWorld) else None
    return {"world": {"name": world_sel.name, **world_sel.config.model_dump(mode="json")},
            "bundle": str(bundle_path), "map": str(map_path), "options": _jsonable(options),
            "goal_pose": _jsonable(goal), "outcome": result.summary(), "steps": result.records}


def method_label(config: Any, bundle: Any, recovery: bool) -> str:
    """``scale (planner cem instead of mppi, novelty ensemble instead of rnd; no recovery)``: the
    method and each run-time component that differs from the method's (novelty: the bundle's)."""
    method = config["method"] if "method" in config else None
    chosen = dict(method.config.components) if method is not None else {}
    if "novelty" in bundle.config:
        chosen["novelty"] = bundle.config["novelty"].name  # what the bundle was trained with
    swapped = [f"{kind} {config[kind].name} instead of {chosen[kind]}" for kind in ("planner", "novelty")
               if kind in config and kind in chosen and config[kind].name != chosen[kind]]
    parts = [", ".join(swapped)] if swapped else []
    parts += [] if recovery else ["no recovery"]
    name = method.name if method is not None else "scale"
    return name + (f" ({'; '.join(parts)})" if parts else "")


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def check_asset_kinds(bundle_path: Path, map_path: Path) -> None:
    """Refuse, in one line and before anything is loaded, a bundle that is not a bundle folder and
    a map that is not a map file (a folder, a dataset, another HDF5 file), from their headers."""
    import h5py

    bundle, tmap = Path(bundle_path), Path(map_path)
    if not bundle.is_dir():
        what = "is a file, not a bundle folder" if bundle.exists() else "does not exist"
        raise ConfigError(f"bundle {bundle} {what}; give the folder `scaleframe train --out` wrote")
    if not (bundle / "manifest.json").is_file() and not (bundle / "config.toml").is_file():
        raise ConfigError(f"bundle {bundle} is a folder but not a bundle (no manifest.json or config.toml); give "
                          "the folder `scaleframe train --out` wrote")
    if not tmap.is_file():
        what = "is a folder, not a map file" if tmap.is_dir() else "does not exist"
        raise ConfigError(f"map {tmap} {what}; build one with `scaleframe map`")
    if not h5py.is_hdf5(tmap):
        raise ConfigError(f"map {tmap} is not a map file (not HDF5); build one with `scaleframe map`")
    try:
        with h5py.File(tmap, "r") as f:
            is_map = "edges" in f and "latents" in f
            is_dataset = "rgb" in f and "action" in f or any(str(k).startswith("traj_") for k in f)
    except (OSError, KeyError, ValueError, RuntimeError) as exc:  # h5py's errors on a torn file
        raise damaged_map(tmap, exc) from None
    if not is_map:
        kind = "a dataset file" if is_dataset else "an HDF5 file but not a map"
        raise ConfigError(f"map {tmap} is {kind} (it has no edges and node latents); give the file `scaleframe "
                          "map --out` wrote")


def check_assets_agree(world_name: str, world_config: Any, bundle_path: Path, map_path: Path) -> None:
    """Refuse, in one line, a bundle, map and world that were not made for each other.

    Compared where both sides record it: the map's scenario, world seed and world scale against the
    simulated world's (a map built at ``world.scale = 0.2`` in the full-size garden would route
    through walls), and the frame size of the bundle, the map's node frames and the world. Reads
    only attributes, so it is cheap enough to run before anything else.
    """
    import h5py

    from scaleframe.data.format import plain

    recorded = bundle_header(bundle_path)
    bundle_size = bundle_image_size(bundle_path)
    if not Path(map_path).is_file() or not h5py.is_hdf5(map_path):
        return  # TopologicalMap.load says what is wrong with the file
    try:
        with h5py.File(map_path, "r") as f:
            attrs = {k: plain(v) for k, v in f.attrs.items()}
            map_size = int(f["rgb"].shape[1]) if "rgb" in f else None
    except (OSError, KeyError, ValueError, RuntimeError) as exc:  # h5py's errors on a torn file
        raise damaged_map(map_path, exc) from None
    world_size = world_config.image_size if isinstance(world_config, FrameSettings) else None
    # a real robot's world has no layout to compare
    simulated = isinstance(world_config, SimulatedWorldSettings)
    layout = {"world_seed": world_config.world_seed, "scale": world_config.scale} if simulated else {}
    for what, path, made in (("map", map_path, attrs), ("bundle", bundle_path, recorded)) if simulated else ():
        checks: list[tuple[str, Any, Any, str]] = []
        if made.get("scenario"):
            checks.append(("the scenario", str(made["scenario"]), world_name, f"--world {made['scenario']}"))
        for key in ("world_seed", "scale"):
            if made.get(key) is not None:
                theirs = float(made[key]) if key == "scale" else int(made[key])
                checks.append((f"world.{key}", theirs, layout[key], f"--set world.{key}={theirs}"))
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


def damaged_map(map_path: Path, exc: BaseException) -> ConfigError:
    """The one line for a map file that cannot be read (truncated by a full disk or a copy cut
    short, or damaged)."""
    return ConfigError(f"map {map_path} cannot be read ({one_line(exc)}): the file is truncated or damaged; build it "
                       "again with `scaleframe map` or copy it again")


def bundle_header(bundle_path: Path) -> dict[str, Any]:
    """What a bundle's ``dataset.json`` records (its data, world and frame size), read without
    loading the bundle: empty when the file is absent; ConfigError (one line) when it is not JSON."""

    path = Path(bundle_path) / "dataset.json"
    if not path.is_file():
        return {}
    return read_json_object(path, ConfigError, "the bundle is damaged: restore it or train it again")


def bundle_image_size(bundle_path: Path) -> int | None:
    """The frame size a bundle was trained on, as its header records it (None where it does not)."""
    size = bundle_header(bundle_path).get("image_size")
    try:
        return int(size[0]) if isinstance(size, list) else (int(size) if size else None)
    except (TypeError, ValueError):
        return None


def _show(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)
