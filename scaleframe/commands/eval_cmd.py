"""``scaleframe eval`` and ``scaleframe ablate``: many fixed trials, many methods, one table."""

from __future__ import annotations

import argparse
import json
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
        parser.add_argument("--methods", default=methods, help=f"comma-separated methods (default {methods})")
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
        parser.add_argument("--train-preset", choices=("quick",), help="training preset for missing bundles")
        parser.add_argument("--yes", action="store_true",
                            help="go ahead when the datasets, bundles and maps to make first would take more "
                                 f"than {CONFIRM_ABOVE_S // 60} minutes (the plan is printed first)")
        parser.add_argument("--quiet", action="store_true")
        add_config_options(parser, kinds=())
        parser.set_defaults(handler=run_eval, table=name)


def _per_method(items: list[str], methods: list[str], flag: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        method, sep, path = item.partition("=")
        if not sep:
            out.update({m: item for m in methods})
        elif method not in methods:
            raise ConfigError(f"{flag} {item!r} names method {method!r}, which is not in --methods")
        else:
            out[method] = path
    return out


def _confirm_plan(pm: ScaleframePluginManager, methods: list[str], scenarios: list[str], bundles: dict[str, str],
                  maps: dict[str, str], overrides: list[str], cache: Path, train_overrides: list[str],
                  args: argparse.Namespace) -> None:
    """Print what will be made before the trials (datasets, bundles, maps) with a time estimate;
    more than CONFIRM_ABOVE_S needs --yes (or --resume, which continues an evaluation agreed to)."""
    from scaleframe.evaluation.pipeline import plan_assets

    planned = {}
    for m in methods:
        if m in bundles and m in maps:
            continue
        for sc in scenarios:
            for step in plan_assets(pm, m, sc, overrides, cache, train_overrides):
                skip = (step.what in ("train", "collect") and m in bundles) or (step.what == "map" and m in maps)
                if not skip:
                    planned.setdefault(step.path, step)
    if not planned:
        return
    total = sum(s.seconds for s in planned.values())
    print(f"eval: first makes {len(planned)} asset(s) in {cache}, about {_duration(total)} on this machine:",
          file=sys.stderr)
    for step in planned.values():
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
    from scaleframe.config import load_config
    from scaleframe.evaluation.metrics import paired_all, summarize
    from scaleframe.evaluation.pipeline import ensure_assets
    from scaleframe.evaluation.report import success_plot, table_markdown, trajectory_plots
    from scaleframe.evaluation.runner import Task, append_row, execute, read_rows, write_sorted
    from scaleframe.evaluation.trials import make_trials

    check_output(args.out, folder=True)
    check_output(args.cache, "--cache", folder=True)
    methods = [m for m in args.methods.split(",") if m]
    scenarios = [s for s in args.scenarios.split(",") if s]
    for kind, flag, names in (("method", "--methods", methods), ("world", "--scenarios", scenarios)):
        unknown = [n for n in names if n not in pm.names(kind)]
        if unknown:
            raise ConfigError(f"{flag}: no {kind} named {unknown[0]!r}; available: {', '.join(pm.names(kind))}")
    overrides = list(args.set) + ([f"eval.trials={args.trials}"] if args.trials else [])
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

        train_overrides = preset_items(args.train_preset, base)
    say = (lambda *a: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    _confirm_plan(pm, methods, scenarios, bundles, maps, overrides, cache, train_overrides, args)
    out.mkdir(parents=True, exist_ok=True)

    # the trials, fixed by eval.seed, and written down so a resumed run checks it meets the same ones
    world_configs, specs = {}, []
    for sc in scenarios:
        cfg = load_config(pm, files=args.config, overrides=overrides, selections={"world": sc})
        world_configs[sc] = cfg["world"].config
        world = cfg.build("world")
        try:
            for d in ecfg.difficulties:
                specs += make_trials(world, sc, ecfg, d, float(getattr(world, "control_rate_hz", 5.0)))
        finally:
            world.close()
    spec_file = out / "trials_spec.json"
    spec_json = [s.to_dict() for s in specs]
    if spec_file.is_file() and args.resume:
        if json.loads(spec_file.read_text()) != json.loads(json.dumps(spec_json)):
            raise ConfigError(f"{spec_file} holds other trials than these settings make; use the same settings "
                              "(--trials, --set eval.*, world.*) to resume, or another --out")
    spec_file.write_text(json.dumps(spec_json, indent=1))

    tasks = []
    for m in methods:
        for sc in scenarios:
            if m in bundles and m in maps:
                bundle, tmap = Path(bundles[m].format(scenario=sc)), Path(maps[m].format(scenario=sc))
            else:
                bundle, tmap = ensure_assets(pm, m, sc, overrides, cache, train_overrides, say)
                bundle = Path(bundles[m].format(scenario=sc)) if m in bundles else bundle
                tmap = Path(maps[m].format(scenario=sc)) if m in maps else tmap
            tasks += [Task(m, s, str(bundle), str(tmap), tuple(overrides), tuple(args.disable_plugin))
                      for s in specs if s.scenario == sc]
    rows = read_rows(results)
    write_sorted(results, rows)  # drops a line cut by an earlier kill
    done = {(r["method"], r["trial_id"]) for r in rows}
    todo = [t for t in tasks if t.key not in done]
    say(f"{len(tasks)} trials, {len(done)} already in {results}, {len(todo)} to run "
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
    rows = [r for r in rows if (r["method"], r["trial_id"]) in {t.key for t in tasks}]
    write_sorted(results, rows)
    summary = {"methods": summarize(rows), "paired": paired_all(rows, ecfg.bootstrap, ecfg.seed),
               "scenarios": scenarios, "difficulties": ecfg.difficulties, "trials_per_cell": ecfg.trials,
               "eval": ecfg.model_dump(mode="json")}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    title = "Table I: navigation in simulation" if args.table == "eval" else "Table II: ablations in simulation"
    (out / "table.md").write_text(table_markdown(summary["methods"], methods, scenarios, ecfg.difficulties, title))
    success_plot(rows, methods, ecfg.difficulties, out / "success_by_difficulty.png")
    trajectory_plots(rows, methods, scenarios, world_configs, pm, out)
    with open(out / "timing.jsonl", "a") as f:
        for t in timing:
            f.write(json.dumps(t) + "\n")
    print(f"{out}: {len(rows)} trials of {len(methods)} methods in {time.time() - started:.0f} s; see "
          f"{out / 'table.md'}")
    print((out / "table.md").read_text())
    return 0

