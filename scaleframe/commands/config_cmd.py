"""``scaleframe config show``: print the resolved configuration as TOML, each value the method
sets marked with a comment (``# method scale``; ``# method ving, fixed`` where the method takes it
away and no configuration can bring it back)."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any

from scaleframe.commands.options import add_config_options, config_from_args
from scaleframe.components import MethodConfig
from scaleframe.config import Config
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("config", help="show the resolved configuration")
    actions = parser.add_subparsers(dest="config_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    show = actions.add_parser("show", help="print the resolved config as TOML (reads back the same), marking "
                              "what the method (--method M) sets")
    add_config_options(show)
    show.set_defaults(handler=show_config)


def method_marks(config: Config) -> dict[str, str]:
    """``{dotted key: comment}`` of the values the configuration's method sets and that it holds:
    the components it names, what it overrides and what it takes away."""
    if "method" not in config:
        return {}
    name, method = config["method"].name, config["method"].config
    assert isinstance(method, MethodConfig)
    resolved = config.to_dict()
    marks: dict[str, str] = {}

    def mark(section: str, key: str, value: Any, note: str) -> None:
        if isinstance(resolved.get(section), dict) and resolved[section].get(key) == value:
            marks[f"{section}.{key}"] = note

    for kind, component in method.components.items():
        mark(kind, "name", component, f"method {name}")
    for section, fields in method.overrides.items():
        for key, value in fields.items():
            mark(section, key, value, f"method {name}")
    for section, fields in method.takes_away.items():
        for key, value in fields.items():
            mark(section, key, value, f"method {name}, fixed")
    return marks


def marked_toml(text: str, marks: dict[str, str]) -> str:
    """TOML ``text`` with ``# comment`` after each top-level table's key that ``marks`` names."""
    out, table = [], ""
    for line in text.splitlines():
        header = re.fullmatch(r"\[([^\[\]]+)\]", line.strip())
        if header:
            table = header.group(1)
        else:
            key = re.match(r"([A-Za-z0-9_-]+) = ", line)
            if key and f"{table}.{key.group(1)}" in marks:
                line = f"{line}  # {marks[f'{table}.{key.group(1)}']}"
        out.append(line)
    return "\n".join(out) + "\n"


def show_config(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    config = config_from_args(args, pm)
    sys.stdout.write(marked_toml(config.to_toml(), method_marks(config)))
    return 0
