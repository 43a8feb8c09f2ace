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
from pathlib import Path
from typing import Any

from scaleframe.config import load_config
from scaleframe.errors import ConfigError
from scaleframe.evaluation.config import EvalConfig
from scaleframe.evaluation.runner import Task, read_rows, write_sorted
from scaleframe.evaluation.trials import TrialSpec, make_trials
from scaleframe.evaluation.world import check_simulated, evaluation_world
from scaleframe.plugins import ScaleframePluginManager

TITLES = {"eval": "Table I: navigation in simulation", "ablate": "Table II: ablations in simulation"}


def scenario_trials(pm: ScaleframePluginManager, scenarios: Sequence[str], files: Sequence[str],
                    overrides: Sequence[str], ecfg: EvalConfig) -> tuple[list[TrialSpec], dict[str, Any]]:
    """The fixed trials of every scenario and difficulty, and each scenario's world settings; a
    world that is not simulated is refused before it is built."""
    specs: list[TrialSpec] = []
    world_configs: dict[str, Any] = {}
    for sc in scenarios:
        cfg = load_config(pm, files=files, overrides=overrides, selections={"world": sc})
        check_simulated(sc, cfg["world"].config)
        world_configs[sc] = cfg["world"].config
        world = cfg.build("world")
        try:
            sim = evaluation_world(world, sc)
            for d in ecfg.difficulties:
                specs += make_trials(sim, sc, ecfg, d)
        finally:
            world.close()
    return specs, world_configs


def check_given_assets(pm: ScaleframePluginManager, methods: Sequence[str], scenarios: Sequence[str],
                       bundles: dict[str, str], maps: dict[str, str], files: Sequence[str],
                       overrides: Sequence[str]) -> None:
    """Refuse, before anything is made or written, a given bundle and map that were not made for a
    scenario's world (:func:`scaleframe.deployment.check_assets_agree`, as ``run`` does)."""
    from scaleframe.deployment import check_assets_agree

    for sc in scenarios:
        world = load_config(pm, files=files, overrides=overrides, selections={"world": sc})["world"]
        for m in methods:
            if m in bundles and m in maps:
                check_assets_agree(sc, world.config, Path(bundles[m].format(scenario=sc)),
                                   Path(maps[m].format(scenario=sc)))


def keep_trial_spec(out: Path, specs: list[TrialSpec], resume: bool) -> None:
    """Write ``trials_spec.json``; a resumed sweep must meet the trials it was started with."""
    spec_file = out / "trials_spec.json"
    spec_json = [s.to_dict() for s in specs]
    if spec_file.is_file() and resume:
        if json.loads(spec_file.read_text()) != json.loads(json.dumps(spec_json)):
            raise ConfigError(f"{spec_file} holds other trials than these settings make; use the same settings "
                              "(--trials, --set eval.*, world.*) to resume, or another --out")
    spec_file.write_text(json.dumps(spec_json, indent=1))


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
    the rows of this sweep's tasks; returns those rows."""
    from scaleframe.evaluation.metrics import paired_all, summarize
    from scaleframe.evaluation.report import success_plot, table_markdown, trajectory_plots

    keys = {t.key for t in tasks}
    rows = [r for r in rows if (r["method"], r["trial_id"]) in keys]
    write_sorted(out / "trials.jsonl", rows)
    every = summarize(rows)
    # diagnostic rows (oracles: the simulator's ground truth) are summarised apart, never paired with methods
    summary = {"methods": {m: s for m, s in every.items() if not s.get("diagnostic")},
               "diagnostics": {m: s for m, s in every.items() if s.get("diagnostic")},
               "paired": paired_all(rows, ecfg.bootstrap, ecfg.seed),
               "scenarios": list(scenarios), "difficulties": ecfg.difficulties, "trials_per_cell": ecfg.trials,
               "eval": ecfg.model_dump(mode="json")}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "table.md").write_text(table_markdown(every, list(methods), list(scenarios), ecfg.difficulties,
                                                 TITLES[table]))
    success_plot(rows, list(methods), ecfg.difficulties, out / "success_by_difficulty.png")
    trajectory_plots(rows, list(methods), list(scenarios), world_configs, pm, out)
    with open(out / "timing.jsonl", "a") as f:
        for t in timing:
            f.write(json.dumps(t) + "\n")
    return rows
