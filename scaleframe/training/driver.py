"""Runs the stages of Algorithm 1 into a bundle folder, resumably.

``out/state.json`` records the finished stages; ``out/checkpoints/stageN.pt`` the unfinished
one. A stage's results are written into the bundle's weight files as soon as it ends, so a later
stage (or a later ``--stage N`` call) starts from them.

Who trains a stage is declared, not looked up: the kinds (:mod:`scaleframe.kinds`) say which
stages write their weights and which they may train themselves. A component that implements
:class:`scaleframe.interfaces.TrainsItself` is asked first (:func:`scaleframe.kinds.stage_owners`),
and the stage's default (:data:`DEFAULT_STAGES`) runs when none of them trains it; a stage a
plugin's kind adds has no default, so its component must train it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scaleframe.boundary import ComponentError, calling, component_label
from scaleframe.bundle import Bundle, read_weights, write_manifest, write_weights
from scaleframe.components import OLD_METHOD_FIELDS, runtime_fields
from scaleframe.config import Config
from scaleframe.errors import ConfigError
from scaleframe.interfaces import LatentSized, TrainsItself
from scaleframe.kinds import stage_outputs, stage_owners, weighted_kinds
from scaleframe.kinds import stages as all_stages
from scaleframe.retired import retired_fields
from scaleframe.training.control import StepCallback
from scaleframe.training.run import TrainingRun
from scaleframe.training.stage1 import train_stage1
from scaleframe.training.stage2 import train_stage2
from scaleframe.training.stage3 import train_stage3
from scaleframe.training.stage4 import train_stage4
from scaleframe.training.stage5 import train_stage5

#: what runs when no owner trains the stage
DEFAULT_STAGES = {1: train_stage1, 2: train_stage2, 3: train_stage3, 4: train_stage4, 5: train_stage5}
STATE = "state.json"


def holdout_split(num_trajectories: int, fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(training, held-out) trajectory positions: a fixed share held out, chosen by the seed."""
    if num_trajectories < 2 or fraction <= 0.0:
        return list(range(num_trajectories)), []
    held_n = min(num_trajectories - 1, max(1, round(fraction * num_trajectories)))
    held = sorted(int(i) for i in np.random.default_rng([seed, 17]).permutation(num_trajectories)[:held_n])
    return [i for i in range(num_trajectories) if i not in held], held


def build_components(config: Config) -> dict[str, Any]:
    torch.manual_seed(config.core.seed)  # initial weights come from the seed alone
    components = {kind: config.build(kind) for kind in weighted_kinds() if kind in config}
    encoder = components["encoder"]
    for kind in ("value", "affordance", "novelty"):
        component = components[kind]
        if isinstance(component, LatentSized) and component.latent_dim != encoder.latent_dim:
            raise ConfigError(f"config field {kind}.latent_dim = {component.latent_dim} but encoder.latent_dim = "
                              f"{encoder.latent_dim}; set them to the same size")
    return components


def run_stage(stage: int, run: TrainingRun) -> dict[str, float]:
    """Train ``stage``: the first owner (:func:`scaleframe.kinds.stage_owners`) whose ``train_stage``
    returns metrics trained it; when none does, the stage's default runs."""
    owners = stage_owners(stage)
    for kind in owners:
        component = run.components.get(kind)
        if isinstance(component, TrainsItself):
            info = run.config[kind].info
            with calling(info, f"train_stage({stage})"):
                metrics = component.train_stage(stage, run)
            if isinstance(metrics, dict):
                return metrics
            if metrics is not None:
                raise ComponentError(f"{component_label(info)}: train_stage({stage}) returned "
                                     f"{type(metrics).__name__}; return a dict of metrics, or None to leave "
                                     "the stage to the next in line")
    if stage not in DEFAULT_STAGES:
        raise ComponentError(f"stage {stage} has no default training and no {' or '.join(owners) or 'component'} "
                             "trained it; its component must implement train_stage "
                             "(scaleframe.interfaces.TrainsItself) and return its metrics")
    return DEFAULT_STAGES[stage](run)


#: config sections a training run does not read: they may differ between a run and its resumption
#: (``train``: step counts may grow; the rest only matter after training, or before it: the
#: dataset's own fingerprint stands for how it was collected)
NOT_TRAINING = ("train", "collect", "map", "navigation", "recovery", "eval", "world", "planner")


def _comparable(config: Config | dict[str, Any], without: tuple[str, ...] = (),
                runtime: dict[str, tuple[str, ...]] | None = None) -> dict[str, Any]:
    """The part of a config that must stay the same for a run to be resumed or re-run stage by stage.
    ``runtime``: per kind, the fields that only deployment reads (a component config's
    ``runtime_fields``, such as how the pose controller drives); they may differ too."""
    out = dict(config.to_dict() if isinstance(config, Config) else config)
    for section in NOT_TRAINING + without:
        out.pop(section, None)
    if isinstance(out.get("method"), dict):
        # what the method sets of the sections training does not read, and the fields it had before
        # they moved there (a bundle's record of an older run)
        method = {k: v for k, v in out["method"].items() if k not in OLD_METHOD_FIELDS}
        for key in ("overrides", "takes_away"):
            if isinstance(method.get(key), dict):
                method[key] = {k: v for k, v in method[key].items() if k not in NOT_TRAINING}
        if not method.get("takes_away"):
            method.pop("takes_away", None)
        out["method"] = method
    for kind, fields in (runtime or {}).items():
        if isinstance(out.get(kind), dict):
            out[kind] = {k: v for k, v in out[kind].items() if k not in fields}
    if without and isinstance(out.get("method"), dict):  # and what the method says of those kinds
        method = dict(out["method"])
        for key in ("components", "overrides"):
            if isinstance(method.get(key), dict):
                method[key] = {k: v for k, v in method[key].items() if k not in without}
        out["method"] = method
    return out


def _free_kinds(state: dict[str, Any], stages: tuple[int, ...], resume: bool) -> tuple[str, ...]:
    """Kinds whose settings may differ from the recorded run's. A stage run again from its start
    (``--stage N`` without ``--resume``) may change the kinds only it produces; a resumed run may
    configure only kinds the record does not know, of stages that have not run (a stage added since:
    a bundle trained before the controller's stage 4 or the place recognizer's stage 5). An
    interrupted stage continues with the settings it began with."""
    if not resume:
        done = set(state["completed"]) - set(stages)
        return tuple(kind for kind in weighted_kinds() if not any(kind in stage_outputs(s) for s in done))
    done = set(state["completed"])
    return tuple(kind for kind in weighted_kinds() if kind not in state["config"]
                 and not any(kind in stage_outputs(s) for s in done))


def _read_state(out: Path) -> dict[str, Any] | None:
    path = out / STATE
    return json.loads(path.read_text()) if path.is_file() else None


def _write_state(out: Path, state: dict[str, Any]) -> None:
    tmp = out / (STATE + ".tmp")
    tmp.write_text(json.dumps(state, indent=2) + "\n")
    tmp.replace(out / STATE)


def _world_novelty(bundle: Bundle, dataset: Any, held: Any, count: int, seed: int,
                   metrics: dict[str, Any]) -> dict[str, float]:
    """The novelty AUROC on world-rendered unseen sets, or nothing (and why) when there is no world."""
    from scaleframe.diagnostics import world_novelty
    from scaleframe.errors import ScaleframeError

    try:
        return world_novelty(bundle, dataset, held, count, seed)
    except (ScaleframeError, ImportError, KeyError, ValueError) as exc:  # in-memory data, other worlds
        metrics["novelty_auroc_skipped"] = f"{type(exc).__name__}: {exc}"
        return {}


def use_robot_limits(config: Config, dataset: Any) -> None:
    """The robot's action limits and its camera's field of view are what the dataset records
    (``v_max``, ``w_max``: the world's action space when it was collected; ``camera_fov_deg``, the
    camera's horizontal field of view), so that each has one source. A value or controller
    component takes them by having an ``action_limits`` or ``camera_hfov_deg`` field; an in-memory
    dataset without the attributes keeps the component's own."""
    attrs = dataset.attrs
    recorded: dict[str, Any] = {}
    if {"v_max", "w_max"} <= set(attrs):
        recorded["action_limits"] = (float(attrs["v_max"]), float(attrs["w_max"]))
    if "camera_fov_deg" in attrs:
        recorded["camera_hfov_deg"] = float(attrs["camera_fov_deg"])
    for kind in ("value", "controller"):
        settings = config[kind].config if kind in config else None
        for field, value in recorded.items():
            if settings is not None and field in type(settings).model_fields:
                setattr(settings, field, value)


def train(config: Config, dataset: Any, out: str | Path, stages: tuple[int, ...] | None = None,
          resume: bool = False, force: bool = False, callback: StepCallback | None = None,
          show_progress: bool = True) -> dict[str, Any]:
    """Train ``stages`` of ``config`` on ``dataset`` (an OfflineDataset) into the bundle folder ``out``.

    resume:   continue an earlier run in ``out``: finished stages are skipped, an unfinished one
              continues from its checkpoint (same config and dataset required).
    force:    start over in a folder that already holds a run.
    callback: called after every update with (stage, step, metrics); raising KeyboardInterrupt
              there stops the run as Ctrl-C does (a checkpoint is written first).
    stages:   the stages to run; None: every stage (:func:`scaleframe.kinds.stages`).
    Returns the metrics written to ``metrics.json``.
    """
    out = Path(out)
    train_cfg = config.core.train
    torch.set_num_threads(train_cfg.threads)
    use_robot_limits(config, dataset)
    components = build_components(config)
    # the stages of the configured kinds (a plugin's kind that no configuration selects adds none)
    every = tuple(s for s in all_stages() if any(kind in components for kind in stage_outputs(s)))
    if stages is None:
        stages = every
    unknown = sorted(set(stages) - set(every))
    if unknown:
        raise ConfigError(f"there is no training stage {unknown[0]}; the stages are "
                          f"{', '.join(str(s) for s in every)}")
    size = int(components["encoder"].image_size)
    if tuple(dataset.image_size) != (size, size):
        h, w = dataset.image_size
        raise ConfigError(f"the dataset holds {h}x{w} images but encoder.image_size = {size}; "
                          f"pass --set encoder.image_size={h}")

    fingerprint = dataset.fingerprint()
    state = _read_state(out)
    if state is not None and not resume:
        if force:
            for path in (out / STATE, out / "checkpoints"):
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
            state = None
        elif stages == every:
            raise ConfigError(f"{out} already holds a training run; pass --resume to continue it or --force "
                              "to start over")
    if state is not None:
        if state["fingerprint"] != fingerprint:
            raise ConfigError(f"{out} was trained on another dataset (fingerprint {state['fingerprint']}, "
                              f"this one {fingerprint}); use another --out or --force")
        free = _free_kinds(state, stages, resume)
        # what only deployment reads, and the fields retired since the record was written, may differ
        runtime = {kind: (*runtime_fields(type(sel.config)), *retired_fields(type(sel.config)))
                   for kind, sel in config.components.items()}
        if _comparable(state["config"], free, runtime) != _comparable(config, free, runtime):
            raise ConfigError(f"{out / 'config.toml'} differs from this run's config outside [train]; use "
                              "the same settings to resume, or another --out, or --force")
    out.mkdir(parents=True, exist_ok=True)
    state = state or {"fingerprint": fingerprint, "config": _comparable(config), "completed": []}
    state["config"] = _comparable(config)  # the same, or with the kinds of a stage added since

    train_ids, held_ids = holdout_split(len(dataset.trajectories), train_cfg.holdout_fraction,
                                        config.core.seed)
    train_data = dataset.subset(train_ids)
    held_data = dataset.subset(held_ids) if held_ids else None
    # earlier stages' results, from the bundle's weight files (not of a kind only the stages run now
    # produce: a stage run again starts from its initial weights, whose shapes its config may change)
    running = [st for st in stages if not (resume and st in state["completed"])]
    for kind, file in weighted_kinds().items():
        path = out / file
        producers = [s for s in every if kind in stage_outputs(s) and s in state["completed"] and s not in running]
        if producers and path.is_file():
            components[kind].load_state_dict(read_weights(path))
    (out / "config.toml").write_text(config.to_toml())
    dataset_info = {
        "fingerprint": fingerprint, "path": str(dataset.path or ""),
        "image_size": list(dataset.image_size), "num_frames": int(dataset.num_frames),
        # the world the data came from, so that run and eval can refuse a bundle from another one
        **{k: dataset.attrs[k] for k in ("scenario", "world_seed", "scale") if k in dataset.attrs},
        "train_trajectories": [dataset.trajectories[i].name for i in train_ids],
        "heldout_trajectories": [dataset.trajectories[i].name for i in held_ids],
    }
    (out / "dataset.json").write_text(json.dumps(dataset_info, indent=2) + "\n")

    run = TrainingRun(config, components, train_data, held_data, out, resume=resume,
                      show_progress=show_progress, callback=callback)
    metrics_path = out / "metrics.json"
    keep = metrics_path.is_file() and state["completed"]
    metrics: dict[str, Any] = json.loads(metrics_path.read_text()) if keep else {}
    for stage in sorted(stages):
        if resume and stage in state["completed"]:
            continue
        missing = [s for s in every if s < stage and s not in state["completed"]]
        if missing:
            raise ConfigError(f"stage {stage} needs stage {missing[0]} first: run `scaleframe train --stage "
                              f"{missing[0]}` (or --stage all) into {out}")
        metrics.update(run_stage(stage, run))
        metrics.setdefault("timings", {}).update(run.timings)
        for kind in (k for k in stage_outputs(stage) if k in components):
            write_weights(out / weighted_kinds()[kind], components[kind])
        # a stage re-run invalidates the stages after it
        state["completed"] = sorted({s for s in state["completed"] if s < stage} | {stage})
        _write_state(out, state)
        metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")

    if all(s in state["completed"] for s in every):
        if held_data is not None:
            from scaleframe.diagnostics import diagnose, verdicts

            bundle = Bundle(config, components, dataset_info)
            diag = diagnose(bundle, held_data, seed=config.core.seed, anchors=train_cfg.diagnostic_anchors)
            if train_cfg.novelty_frames:
                diag.update(_world_novelty(bundle, dataset, held_data, train_cfg.novelty_frames,
                                           config.core.seed, metrics))
            metrics["diagnostics"] = diag
            metrics["diagnostics_pass"] = verdicts(diag)
            metrics["diagnostics_data"] = f"{len(held_ids)} held-out trajectories"
        metrics_path.write_text(json.dumps(metrics, indent=2) + "\n")
        write_manifest(out)
    return metrics
