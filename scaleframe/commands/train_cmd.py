"""``scaleframe train``: the stages of Algorithm 1 (and the controller's, stage 4, and the place recognizer's,
stage 5) on a dataset, into a bundle."""

from __future__ import annotations

import argparse
import json

from scaleframe.commands.options import add_config_options, check_output
from scaleframe.config import PRESET_KEY, Config, load_config
from scaleframe.errors import ConfigError
from scaleframe.kinds import shorthand_kinds
from scaleframe.plugins import ScaleframePluginManager
from scaleframe.training.config import preset_names


def stage_choice(text: str) -> str:
    """``--stage``: ``all`` or a stage's number (which stages there are, the configuration's kinds say)."""
    if text == "all" or (text.isdigit() and int(text) >= 1):
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is not a stage: give its number (1, 2, ...) or 'all'")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("train", help="train a method on a dataset into a bundle (Algorithm 1)")
    parser.add_argument("--dataset", required=True, metavar="PATH",
                        help="dataset folder from `scaleframe collect` (or an older single-file dataset, .h5)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="bundle folder to write, e.g. bundles/garden")
    parser.add_argument("--stage", default="all", type=stage_choice, metavar="N|all",
                        help="run one stage (its predecessors must be done in --out) or all; 1-3 are Algorithm "
                        "1's, 4 the local controller's, 5 the place recognizer's, and a plugin's kind may add "
                        "more (add one to a bundle trained before it with --stage N --resume)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--force", action="store_true", help="start over in an --out that holds a run")
    parser.add_argument("--preset", choices=preset_names(),
                        help="named settings (scaleframe/training/presets/NAME.toml) under --config and --set")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_config_options(parser)
    parser.set_defaults(handler=run_train)


def preset_items(name: str | None) -> list[str]:
    """The ``--set`` item that selects preset ``name`` (none for None), for any method.

    The preset applies per component when a config resolves (:func:`scaleframe.config.resolve`),
    so the same item serves every method.
    """
    return [] if name is None else [f"{PRESET_KEY}={name}"]


def config_with_preset(args: argparse.Namespace, pm: ScaleframePluginManager) -> Config:
    selections = {k: getattr(args, f"select_{k}", None) for k in shorthand_kinds()}
    overrides = preset_items(args.preset) + list(args.set)
    return load_config(pm, files=args.config, overrides=overrides, selections=selections)


def run_train(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data import OfflineDataset
    from scaleframe.training.driver import train

    check_output(args.out, folder=True)
    config = config_with_preset(args, pm)
    dataset = OfflineDataset.open(args.dataset)  # train() refuses another size than the encoder's
    stages = None if args.stage == "all" else (int(args.stage),)
    if args.resume and args.force:
        raise ConfigError("--resume and --force contradict each other; pass one")
    metrics = train(config, dataset, args.out, stages=stages, resume=args.resume, force=args.force,
                    show_progress=not args.quiet)
    for stage, t in sorted(metrics.get("timings", {}).items()):
        print(f"{stage}: {t['steps']:.0f} updates in {t['seconds']:.0f} s ({t['steps_per_s']:.1f} updates/s)")
    diag = metrics.get("diagnostics")
    if diag:
        shown = {k: round(v, 3) for k, v in diag.items() if k in metrics.get("diagnostics_pass", {})}
        print(f"diagnostics on {metrics.get('diagnostics_data')}: {json.dumps(shown)}")
    print(f"bundle written to {args.out}")
    return 0
