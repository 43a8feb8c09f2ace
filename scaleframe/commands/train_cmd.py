"""``scaleframe train``: the three stages of Algorithm 1 on a dataset, into a bundle folder."""

from __future__ import annotations

import argparse
import json

from scaleframe.commands.options import SHORTHAND_KINDS, add_config_options, check_output
from scaleframe.config import Config, load_config
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager
from scaleframe.training.config import PRESETS, TrainConfig


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("train", help="train a method on a dataset into a bundle (Algorithm 1)")
    parser.add_argument("--dataset", required=True, metavar="PATH",
                        help="HDF5 dataset from `scaleframe collect`")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="bundle folder to write, e.g. bundles/garden")
    parser.add_argument("--stage", default="all", choices=["1", "2", "3", "all"],
                        help="run one stage (its predecessors must be done in --out) or all")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--force", action="store_true", help="start over in an --out that holds a run")
    parser.add_argument("--preset", choices=sorted(PRESETS), help="named settings applied before --set")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_config_options(parser)
    parser.set_defaults(handler=run_train)


def preset_items(name: str | None, base: Config) -> list[str]:
    """The preset's --set items that apply to the selected components (others are skipped)."""
    if name is None:
        return []
    items = []
    for item in PRESETS[name]:
        section, field = item.split("=", 1)[0].split(".", 1)
        if section == "train":
            known = field in TrainConfig.model_fields
        else:
            known = section in base and field in type(base[section].config).model_fields
        if known:
            items.append(item)
    return items


def config_with_preset(args: argparse.Namespace, pm: ScaleframePluginManager) -> Config:
    selections = {k: getattr(args, f"select_{k}", None) for k in SHORTHAND_KINDS}
    base = load_config(pm, files=args.config, overrides=args.set, selections=selections)
    overrides = preset_items(args.preset, base) + list(args.set)
    return load_config(pm, files=args.config, overrides=overrides, selections=selections)


def run_train(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.data import OfflineDataset
    from scaleframe.interfaces import FrameSettings
    from scaleframe.training.driver import STAGES, train

    check_output(args.out, folder=True)
    config = config_with_preset(args, pm)
    encoder = config["encoder"].config  # an encoder whose settings fix the frame size refuses other data
    size = encoder.image_size if isinstance(encoder, FrameSettings) else None
    dataset = OfflineDataset.open(args.dataset, image_size=size)
    stages = STAGES if args.stage == "all" else (int(args.stage),)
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
