"""``scaleframe eval`` and ``scaleframe ablate``: many fixed trials, many methods, one table."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from scaleframe.commands.options import add_config_options, check_output, count
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager

TABLE1_METHODS = "scale,scale-norecovery,revind,ving"
TABLE2_METHODS = "scale,scale-no-rnn,scale-no-rnd,scale-no-rnn-rnd,scale-no-affordance"
SCENARIOS = "garden,office_park,plaza"
#: an evaluation that must first collect, train or map for longer than this asks for --yes
CONFIRM_ABOVE_S = 300


def register(sub: argparse._SubParsersAction) -> None:
    for name, methods, help_text in (("eval", TABLE1_METHODS, "Table I: methods on fixed trials"),
                                     ("ablate", TABLE2_METHODS, "Table II: ablations on fixed trials")):
        parser = sub.add_parser(name, help=help_text)
        parser.add_argument("--methods", default=methods,
                            help=f"comma-separated methods (default {methods}); LABEL=METHOD runs METHOD under its "
                                 "own row name, e.g. to compare one method on two maps (--map LABEL=PATH)")
        parser.add_argument("--scenarios", default=SCENARIOS, help=f"comma-separated worlds (default {SCENARIOS})")
        parser.add_argument("--trials", type=count(1), help="trials per scenario and difficulty (eval.trials, 10)")
        parser.add_argument("--out", required=True, help="folder for trials.jsonl, summary.json, table.md, plots")
        parser.add_argument("--workers", type=count(1), default=1, help="parallel worker processes or Ray actors")
        parser.add_argument("--executor", choices=("local", "ray"), default="local")
        parser.add_argument("--ray-address", help="an existing Ray cluster (default: start one on this machine)")
        parser.add_argument("--resume", action="store_true", help="keep the trials already in --out")
        parser.add_argument("--bundle", action="append", default=[], metavar="[METHOD=]PATH",
                            help="a trained bundle ({scenario} is replaced), instead of training one")
        parser.add_argument("--map", action="append", default=[], metavar="[METHOD=]PATH",
                            help="a map file ({scenario} is replaced), instead of building one")
        parser.add_argument("--cache", help="where missing datasets, bundles and maps go (default <out>/assets)")
        parser.add_argument("--dataset", metavar="PATH",
                            help="the data whose frames decide which goals are places the data saw (trial spec 2; "
                                 "{scenario} is replaced); default: the evaluation's own collection in --cache, "
                                 "collected first if missing, or the data a given bundle was trained on")
        parser.add_argument("--train-preset", choices=("quick",), help="training preset for missing bundles")
        parser.add_argument("--yes", action="store_true",
                            help="go ahead when the datasets, bundles and maps to make first would take more "
                                 f"than {CONFIRM_ABOVE_S // 60} minutes (the plan is printed first)")
        parser.add_argument("--quiet", action="store_true")
        add_config_options(parser, kinds=())
        parser.set_defaults(handler=run_eval, table=name)


def parse_methods(text: str, known: list[str]) -> tuple[list[str], dict[str, str]]:
    """``--methods``: the rows' names in order and the method each runs. An item is a method, or
    ``LABEL=METHOD`` (the method under a name of its own, so one method can have several rows,
    each with its own ``--bundle`` / ``--map LABEL=PATH``); a bad item is one line naming it."""
    labels: list[str] = []
    components: dict[str, str] = {}
    for item in (i.strip() for i in text.split(",")):
        if not item:
            continue
        label, sep, method = (part.strip() for part in item.partition("="))
        method = method if sep else label
        if method not in known:
            raise ConfigError(f"--methods {item!r}: no method named {method!r}; available: {', '.join(known)}")
        if not label or not all(c.isalnum() or c in "-_." for c in label):
            raise ConfigError(f"--methods {item!r}: a label is letters, digits, '-', '_' or '.'; "
                              "write LABEL=METHOD, e.g. oracle-drive-oldmap=oracle-drive")
        if label in known and label != method:
            raise ConfigError(f"--methods {item!r}: the label {label!r} is another method's name; choose another "
                              "label")
        if label in components:
            raise ConfigError(f"--methods: {label!r} is named twice; give each row its own label (LABEL=METHOD)")
        labels.append(label)
        components[label] = method
    if not labels:
        raise ConfigError("--methods is empty; name at least one method, e.g. --methods scale")
    return labels, components


def _refuse_diagnostics_off_simulation(pm: ScaleframePluginManager, methods: list[str], components: dict[str, str],
                                       scenarios: list[str], files: list[str], overrides: list[str]) -> None:
    """A diagnostic method (``oracle-*``) reads the simulator's ground truth: a world that is not
    simulated is refused in one line that says so, before anything is built."""
    from scaleframe.config import load_config
    from scaleframe.evaluation.oracles import check_world_settings, diagnostic_of_method

    diagnostics = {m: d for m in methods if (d := diagnostic_of_method(pm, components[m])) is not None}
    if not diagnostics:
        return
    for sc in scenarios:
        world = load_config(pm, files=files, overrides=overrides, selections={"world": sc})["world"]
        for m, d in diagnostics.items():
            check_world_settings(m if m == components[m] else f"{m}={components[m]}", d, sc, world.config)


def _per_method(items: list[str], methods: list[str], flag: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        method, sep, path = item.partition("=")
        if not sep:
            out.update({m: item for m in methods})
        elif method not in methods:
            raise ConfigError(f"{flag} {item!r} names method {method!r}, which is not in --methods (a label of "
                              "--methods LABEL=METHOD is named by its label)")
        else:
            out[method] = path
    return out


def _confirm_plan(pm: ScaleframePluginManager, methods: list[str], scenarios: list[str], bundles: dict[str, str],
                  maps: dict[str, str], overrides: list[str], cache: Path, train_overrides: list[str],
                  args: argparse.Namespace, components: dict[str, str] | None = None) -> None:
    """Print what will be made before the trials (datasets, bundles, maps) with a time estimate;
    more than CONFIRM_ABOVE_S needs --yes (or --resume, which continues an evaluation agreed to)."""
    from scaleframe.evaluation.pipeline import planned_assets

    planned = planned_assets(pm, methods, scenarios, bundles, maps, overrides, cache, train_overrides, components)
    if not planned:
        return
    total = sum(s.seconds for s in planned)
    print(f"eval: first makes {len(planned)} asset(s) in {cache}, about {_duration(total)} on this machine:",
          file=sys.stderr)
    for step in planned:
        print(f"  {step.what:<7} {step.path}  ({step.detail}; about {_duration(step.seconds)})", file=sys.stderr)
    if total > CONFIRM_ABOVE_S and not (args.yes or args.resume):
        raise ConfigError(f"making these first takes about {_duration(total)}; pass --yes to go ahead, or give "
                          "trained ones with --bundle and --map")


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def run_eval(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.components import preflight_world
    from scaleframe.config import load_config
    from scaleframe.evaluation.runner import append_row, execute
    from scaleframe.evaluation.sweep import (
        check_given_assets,
        check_resumed_world,
        keep_trial_spec,
        make_tasks,
        pending,
        scenario_trials,
        trial_data,
        trial_spec_document,
        world_settings,
        write_reports,
    )

    check_output(args.out, folder=True)
    check_output(args.cache, "--cache", folder=True)
    methods, components = parse_methods(args.methods, list(pm.names("method")))
    scenarios = [s for s in args.scenarios.split(",") if s]
    unknown = [n for n in scenarios if n not in pm.names("world")]
    if unknown:
        raise ConfigError(f"--scenarios: no world named {unknown[0]!r}; available: {', '.join(pm.names('world'))}")
    overrides = list(args.set) + ([f"eval.trials={args.trials}"] if args.trials else [])
    _refuse_diagnostics_off_simulation(pm, methods, components, scenarios, args.config, overrides)
    base = load_config(pm, files=args.config, overrides=overrides, selections={"world": scenarios[0]})
    ecfg = base.core.eval
    out = Path(args.out)
    results = out / "trials.jsonl"
    if results.exists() and not args.resume:
        raise ConfigError(f"{results} exists; pass --resume to continue it or choose another --out")
    bundles = _per_method(args.bundle, methods, "--bundle")
    maps = _per_method(args.map, methods, "--map")
    cache = Path(args.cache) if args.cache else out / "assets"
    train_overrides = []
    if args.train_preset:
        from scaleframe.commands.train_cmd import preset_items

        train_overrides = preset_items(args.train_preset)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    check_given_assets(pm, methods, scenarios, bundles, maps, args.config, overrides)
    for sc in scenarios:  # a world that cannot be built (no GL library) is refused before any work
        world_sel = load_config(pm, files=args.config, overrides=overrides, selections={"world": sc})["world"]
        preflight_world(world_sel.info.component.factory, world_sel.config)
    if args.resume:  # trials drawn in another world are refused before anything is made
        check_resumed_world(out / "trials_spec.json", world_settings(
            {sc: load_config(pm, files=args.config, overrides=overrides, selections={"world": sc})["world"].config
             for sc in scenarios}))
    _confirm_plan(pm, methods, scenarios, bundles, maps, overrides, cache, train_overrides, args, components)
    out.mkdir(parents=True, exist_ok=True)

    makes = any(m not in bundles or m not in maps for m in methods)
    data = trial_data(pm, scenarios, args.dataset, args.config, overrides, cache, ecfg, say,
                      list(dict.fromkeys(bundles.values())), makes)
    specs, world_configs = scenario_trials(pm, scenarios, args.config, overrides, ecfg, data)
    keep_trial_spec(out, specs, args.resume, trial_spec_document(specs, ecfg, data, world_configs))
    tasks = make_tasks(pm, methods, scenarios, specs, bundles, maps, overrides, cache, train_overrides,
                       args.disable_plugin, say, components)
    rows, todo = pending(results, tasks)
    say(f"{len(tasks)} trials, {len(tasks) - len(todo)} already in {results}, {len(todo)} to run "
        f"({args.executor}, {args.workers} worker(s))")
    timing: list[dict[str, object]] = []
    started = time.time()

    def on_row(row: dict, seconds: float) -> None:
        append_row(results, row)
        rows.append(row)
        timing.append({"method": row["method"], "trial_id": row["trial_id"], "wall_s": round(seconds, 2)})
        say(f"[{len(rows)}/{len(tasks)}] {row['method']} {row['trial_id']}: "
            f"{'success' if row['success'] else row['reason']} ({row['distance_m']:.0f} m, {seconds:.0f} s)")

    execute(todo, args.executor, args.workers, args.ray_address, on_row)
    rows = write_reports(out, rows, tasks, methods, scenarios, ecfg, world_configs, pm, args.table, timing)
    print(f"{out}: {len(rows)} trials of {len(methods)} methods in {time.time() - started:.0f} s; see "
          f"{out / 'table.md'}")
    print((out / "table.md").read_text())
    return 0
