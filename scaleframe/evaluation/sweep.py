"""An evaluation sweep (``eval``, ``ablate``): every method on the same fixed trials, one table.

The steps, in order: the trials of each scenario, fixed by ``eval.seed`` and written down so that
a resumed sweep checks it meets the same ones (:func:`scenario_trials`, :func:`keep_trial_spec`);
one task per method and trial, on given or made assets (:func:`make_tasks`); the rows already in
the results file and those still to run (:func:`pending`); and once they have run, the summary,
the table and the plots (:func:`write_reports`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scaleframe.config import load_config
from scaleframe.errors import ConfigError, ScaleframeError
from scaleframe.evaluation.config import EvalConfig
from scaleframe.evaluation.runner import Task, read_rows, write_sorted
from scaleframe.evaluation.trials import TRIAL_SPEC_VERSION, TrialSpec, make_trials, read_trial_spec
from scaleframe.evaluation.world import check_simulated, evaluation_world
from scaleframe.plugins import ScaleframePluginManager


@dataclass(frozen=True)
class TrialData:
    """The dataset a scenario's trial goals were checked against (trial spec 2)."""

    path: Path
    poses: np.ndarray  # float [N, 3], the ground-truth pose of every frame
    fingerprint: str


def trial_data(pm: ScaleframePluginManager, scenarios: Sequence[str], dataset: str | None, files: Sequence[str],
               overrides: list[str], cache: Path, ecfg: EvalConfig, say: Callable[[str], None],
               bundles: Sequence[str] = (), makes_assets: bool = True) -> dict[str, TrialData]:
    """Per scenario, the dataset whose frames say which goals are places the data saw (trial spec 2):
    ``dataset`` ({scenario} replaced); else the dataset a given bundle (``bundles``, {scenario}
    replaced) was trained on, where it is still there unchanged (same fingerprint); else, when the
    evaluation makes assets anyway, its own collection in ``cache`` (collected first if missing).
    Empty when ``eval.goal_seen_m`` is 0. A world that is not simulated is refused first."""
    from scaleframe.data import OfflineDataset
    from scaleframe.evaluation.pipeline import ensure_dataset

    for sc in scenarios:
        check_simulated(sc, load_config(pm, files=files, overrides=overrides, selections={"world": sc})["world"].config)
    if not ecfg.goal_seen_m:
        return {}
    out = {}
    for sc in scenarios:
        data = OfflineDataset.open(Path(dataset.format(scenario=sc))) if dataset else _trained_on(bundles, sc)
        if data is None:
            if not makes_assets:
                raise ConfigError(f"trial spec 2 draws goals the data saw, and no given bundle of {sc} records data "
                                  "that is still there: pass --dataset DATA ({scenario} is replaced), or --set "
                                  "eval.goal_seen_m=0 for any goal")
            data = OfflineDataset.open(ensure_dataset(pm, sc, overrides, cache, say))
        poses = data.load_gt_pose()
        if poses is None:
            raise ConfigError(f"--dataset {data.path}: holds no ground-truth poses, so it cannot say which goals the "
                              "data saw; give a simulated collection, or --set eval.goal_seen_m=0 for any goal")
        out[sc] = TrialData(Path(data.path), poses, data.fingerprint())
    return out


def _trained_on(bundles: Sequence[str], scenario: str) -> Any:
    """The dataset (opened) a given bundle of ``scenario`` records it was trained on, if it is still
    there with the same fingerprint; else None."""
    from scaleframe.data import OfflineDataset

    for template in bundles:
        record = Path(template.format(scenario=scenario)) / "dataset.json"
        try:
            info = json.loads(record.read_text())
            path = Path(info["path"])
            if not path.exists():
                continue
            data = OfflineDataset.open(path)
            if data.fingerprint() == info.get("fingerprint"):
                return data
        except (OSError, KeyError, TypeError, ValueError, ScaleframeError):
            continue
    return None


def scenario_trials(pm: ScaleframePluginManager, scenarios: Sequence[str], files: Sequence[str],
                    overrides: Sequence[str], ecfg: EvalConfig,
                    data: dict[str, TrialData] | None = None) -> tuple[list[TrialSpec], dict[str, Any]]:
    """The fixed trials of every scenario and difficulty (goals the data of ``data`` saw, where
    given: :func:`trial_data`), and each scenario's world settings; a world that is not simulated
    is refused before it is built."""
    specs: list[TrialSpec] = []
    world_configs: dict[str, Any] = {}
    for sc in scenarios:
        cfg = load_config(pm, files=files, overrides=overrides, selections={"world": sc})
        check_simulated(sc, cfg["world"].config)
        world_configs[sc] = cfg["world"].config
        world = cfg.build("world")
        try:
            sim = evaluation_world(world, sc)
            poses = data[sc].poses if data and sc in data else None
            for d in ecfg.difficulties:
                specs += make_trials(sim, sc, ecfg, d, data_poses=poses)
        finally:
            world.close()
    return specs, world_configs


def check_given_assets(pm: ScaleframePluginManager, methods: Sequence[str], scenarios: Sequence[str],
                       bundles: dict[str, str], maps: dict[str, str], files: Sequence[str],
                       overrides: Sequence[str]) -> None:
    """Refuse, before anything is made or written, a given bundle and map that were not made for a
    scenario's world (:func:`scaleframe.deployment.check_assets_agree`, as ``run`` does)."""
    from scaleframe.deployment import check_assets_agree
    from scaleframe.world_record import bundle_record, map_record, refuse_other_world, world_layout

    for sc in scenarios:
        world = load_config(pm, files=files, overrides=overrides, selections={"world": sc})["world"]
        layout = world_layout(sc, world.config)
        for m in methods:  # a bundle or a map given alone is checked too
            if m in bundles:
                bundle = Path(bundles[m].format(scenario=sc))
                refuse_other_world(f"bundle {bundle}", bundle_record(bundle), layout)
            if m in maps:
                tmap = Path(maps[m].format(scenario=sc))
                refuse_other_world(f"map {tmap}", map_record(tmap), layout)
            if m in bundles and m in maps:
                check_assets_agree(sc, world.config, Path(bundles[m].format(scenario=sc)),
                                   Path(maps[m].format(scenario=sc)))


def trial_spec_document(specs: list[TrialSpec], ecfg: EvalConfig, data: dict[str, TrialData],
                        world_configs: dict[str, Any] | None = None) -> dict[str, Any]:
    """What ``trials_spec.json`` holds: the spec version, the world each scenario's trials were
    drawn in (``worlds``: world seed and scale, :mod:`scaleframe.world_record`), how goals were
    checked against which data (by fingerprint), and the trials."""
    version = TRIAL_SPEC_VERSION if data else 1
    doc: dict[str, Any] = {"version": version}
    if world_configs:
        doc["worlds"] = world_settings(world_configs)
    if data:
        doc["goal_seen"] = {"within_m": ecfg.goal_seen_m, "within_rad": ecfg.goal_seen_rad,
                            "datasets": {sc: d.fingerprint for sc, d in data.items()}}
    doc["trials"] = [s.to_dict() for s in specs]
    return doc


def keep_trial_spec(out: Path, specs: list[TrialSpec], resume: bool, doc: dict[str, Any] | None = None) -> None:
    """Write ``trials_spec.json`` (``doc``: :func:`trial_spec_document`; by default a version-1 list);
    a resumed sweep must meet the trials it was started with."""
    from scaleframe.world_record import spec_worlds

    spec_file = out / "trials_spec.json"
    spec_json: Any = doc if doc is not None else [s.to_dict() for s in specs]
    if spec_file.is_file() and resume:
        old = read_trial_spec(spec_file)
        new = json.loads(json.dumps(spec_json))
        new = new if isinstance(new, dict) else {"version": 1, "trials": new}
        check_resumed_world(spec_file, spec_worlds(new))
        # a spec written before specs recorded their world resumes when its trials are the same
        if {k: v for k, v in old.items() if k != "worlds"} != {k: v for k, v in new.items() if k != "worlds"}:
            raise ConfigError(f"{spec_file} holds other trials than these settings make; use the same settings "
                              "(--trials, --set eval.*, world.*) to resume, or another --out")
    spec_file.write_text(json.dumps(spec_json, indent=1))


def check_resumed_world(spec_file: Path, worlds: dict[str, dict[str, Any]]) -> None:
    """Refuse, in one line, to resume the trials of ``spec_file`` (if it is there) in another world
    than ``worlds`` (per scenario, its world seed and scale: :func:`world_settings`), before any
    work; a spec that does not record its world is left to the comparison of its trials."""
    from scaleframe.world_record import difference, fix, label, show, spec_worlds

    if not spec_file.is_file():
        return
    try:
        recorded = spec_worlds(read_trial_spec(spec_file))
    except (OSError, ValueError):
        raise ConfigError(f"{spec_file} is not a trial spec (not JSON); resume into the --out that an evaluation "
                          "wrote, or choose another --out") from None
    for sc, theirs in recorded.items():
        found = difference(theirs, worlds.get(sc, {}))
        if found is not None:
            key, was, now = found
            raise ConfigError(f"{spec_file} holds trials drawn in another world ({sc}: {label(key)} = {show(was)}, "
                              f"these settings give {show(now)}); pass {fix(key, was)} to resume it, or another "
                              "--out")


def world_settings(world_configs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per scenario, the world seed and scale of its simulated world's settings (what trial specs,
    summaries and tables record)."""
    from scaleframe.world_record import spec_world_document, world_layout

    layouts = {sc: world_layout(sc, cfg) for sc, cfg in world_configs.items()}
    return spec_world_document({sc: layout for sc, layout in layouts.items() if layout is not None})


def make_tasks(pm: ScaleframePluginManager, methods: Sequence[str], scenarios: Sequence[str],
               specs: Sequence[TrialSpec], bundles: dict[str, str], maps: dict[str, str], overrides: list[str],
               cache: Path, train_overrides: list[str], disabled: Sequence[str],
               say: Callable[[str], None], components: dict[str, str] | None = None) -> list[Task]:
    """One task per method (or label: ``components`` maps a label to its method) and trial; its
    bundle and map are the given ones (``{scenario}`` replaced) or made in ``cache`` (collected,
    trained, mapped) where missing."""
    from scaleframe.evaluation.pipeline import ensure_assets

    components = components or {}
    tasks = []
    for m in methods:
        component = components.get(m, m)
        for sc in scenarios:
            if m in bundles and m in maps:
                bundle, tmap = Path(bundles[m].format(scenario=sc)), Path(maps[m].format(scenario=sc))
            else:
                bundle, tmap = ensure_assets(pm, component, sc, overrides, cache, train_overrides, say)
                bundle = Path(bundles[m].format(scenario=sc)) if m in bundles else bundle
                tmap = Path(maps[m].format(scenario=sc)) if m in maps else tmap
            tasks += [Task(m, s, str(bundle), str(tmap), tuple(overrides), tuple(disabled),
                           "" if component == m else component)
                      for s in specs if s.scenario == sc]
    return tasks


def pending(results: Path, tasks: Sequence[Task]) -> tuple[list[dict[str, Any]], list[Task]]:
    """The rows already in ``results`` (a line cut by an earlier kill dropped) and the tasks to run."""
    rows = read_rows(results)
    write_sorted(results, rows)
    done = {(r["method"], r["trial_id"]) for r in rows}
    return rows, [t for t in tasks if t.key not in done]


def write_reports(out: Path, rows: list[dict[str, Any]], tasks: Sequence[Task], methods: Sequence[str],
                  scenarios: Sequence[str], ecfg: EvalConfig, world_configs: dict[str, Any],
                  pm: ScaleframePluginManager, table: str, timing: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The sorted results file, ``summary.json``, ``table.md``, the plots and ``timing.jsonl``, for
    the rows of this sweep's tasks; returns those rows. Both reports say which trial spec version
    (``trials_spec.json`` in ``out``) the rows were run on."""
    spec_file = out / "trials_spec.json"
    spec_version = read_trial_spec(spec_file)["version"] if spec_file.is_file() else None
    from scaleframe.evaluation.metrics import paired_all, summarize
    from scaleframe.evaluation.report import TITLES, success_plot, table_markdown, trajectory_plots

    keys = {t.key for t in tasks}
    rows = [r for r in rows if (r["method"], r["trial_id"]) in keys]
    write_sorted(out / "trials.jsonl", rows)
    every = summarize(rows)
    # diagnostic rows (oracles: the simulator's ground truth) are summarised apart, never paired with methods
    summary = {"methods": {m: s for m, s in every.items() if not s.get("diagnostic")},
               "diagnostics": {m: s for m, s in every.items() if s.get("diagnostic")},
               "paired": paired_all(rows, ecfg.bootstrap, ecfg.seed),
               "trial_spec_version": spec_version,
               "worlds": world_settings(world_configs),
               "scenarios": list(scenarios), "difficulties": ecfg.difficulties, "trials_per_cell": ecfg.trials,
               "eval": ecfg.model_dump(mode="json")}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "table.md").write_text(table_markdown(every, list(methods), list(scenarios), ecfg.difficulties,
                                                 TITLES[table], spec_version, summary["worlds"]))
    success_plot(rows, list(methods), ecfg.difficulties, out / "success_by_difficulty.png")
    trajectory_plots(rows, list(methods), list(scenarios), world_configs, pm, out)
    with open(out / "timing.jsonl", "a") as f:
        for t in timing:
            f.write(json.dumps(t) + "\n")
    return rows
