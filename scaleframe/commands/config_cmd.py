"""``scaleframe config show``: print the resolved configuration as TOML."""

from __future__ import annotations

import argparse
import sys

from scaleframe.commands.options import add_config_options, config_from_args
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("config", help="show the resolved configuration")
    actions = parser.add_subparsers(dest="config_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    show = actions.add_parser("show", help="print the resolved config as TOML (reads back the same)")
    add_config_options(show)
    show.set_defaults(handler=show_config)


def show_config(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    sys.stdout.write(config_from_args(args, pm).to_toml())
    return 0
