"""``scaleframe plugins``: every registered component, and the plugins that failed to load."""

from __future__ import annotations

import argparse
import json

from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("plugins", help="list the registered components")
    parser.add_argument("--json", action="store_true", help="print a JSON array of components")
    parser.set_defaults(handler=list_plugins)


def list_plugins(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    rows = [
        {
            "kind": info.kind,
            "name": info.name,
            "plugin": info.plugin,
            "module": info.module,
            "config": info.component.config.__name__,
            "description": info.component.description,
        }
        for info in pm.components()
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no components registered")
    width = {key: max([len(key)] + [len(str(r[key])) for r in rows]) for key in ("kind", "name",
                                                                                   "plugin")}
    header = {"kind": "KIND", "name": "NAME", "plugin": "PLUGIN", "description": "DESCRIPTION"}
    for row in [header, *rows]:
        print(f"{row['kind']:<{width['kind']}}  {row['name']:<{width['name']}}  "
              f"{row['plugin']:<{width['plugin']}}  {row['description']}")
    for name, error in sorted(pm.failed.items()):
        print(f"(failed to load: {name}: {error})")
    return 0
