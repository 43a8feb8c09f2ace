"""Command-line options shared by the commands that read a configuration."""

from __future__ import annotations

import argparse

from scaleframe.config import Config, load_config
from scaleframe.plugins import ScaleframePluginManager

#: kinds that have a ``--KIND NAME`` shorthand for ``--set KIND.name=NAME``
SHORTHAND_KINDS = ("method", "world", "encoder", "value", "affordance", "novelty", "planner")


def add_config_options(parser: argparse.ArgumentParser, kinds: tuple[str, ...] = SHORTHAND_KINDS
                       ) -> None:
    """``--config FILE``, ``--set KEY=VALUE`` and ``--KIND NAME`` for the given kinds."""
    parser.add_argument("--config", action="append", default=[], metavar="FILE",
                        help="TOML config file (repeatable; later files win)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="set",
                        help="override one field, e.g. --set world.scale=0.2 (repeatable)")
    for kind in kinds:
        parser.add_argument(f"--{kind}", metavar="NAME", dest=f"select_{kind}",
                            help=f"the {kind} component to use (short for --set {kind}.name=NAME)")


def config_from_args(args: argparse.Namespace, pm: ScaleframePluginManager) -> Config:
    selections = {k: getattr(args, f"select_{k}", None) for k in SHORTHAND_KINDS}
    return load_config(pm, files=args.config, overrides=args.set, selections=selections)
