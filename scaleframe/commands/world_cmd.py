"""``scaleframe world show NAME --out FILE.png``: a top-down picture of a world's layout."""

from __future__ import annotations

import argparse
from pathlib import Path

from scaleframe.commands.options import add_config_options, check_output, config_from_args
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("world", help="inspect a world")
    actions = parser.add_subparsers(dest="world_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    show = actions.add_parser("show", help="write a top-down picture of a world's layout")
    show.add_argument("name", nargs="?", help="the world (default: the configured one)")
    show.add_argument("--out", required=True, metavar="FILE.png", help="where to write it")
    show.add_argument("--px-per-m", type=float, default=None, help="resolution (pixels per m)")
    add_config_options(show)
    show.set_defaults(handler=show_world)


def show_world(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    check_output(args.out)
    if args.name is not None:
        args.select_world = args.name
    selection = config_from_args(args, pm)["world"]
    # a world that can be drawn offers top_down(config) on its factory (no model is built)
    top_down = getattr(selection.info.component.factory, "top_down", None)
    if top_down is None:
        raise ConfigError(f"world {selection.name!r} has no top-down view; pick a simulated "
                          "world (see `scaleframe plugins`)")
    import cv2  # only this command needs OpenCV

    out = Path(args.out)
    image = top_down(selection.config, args.px_per_m)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image):
        raise ConfigError(f"cannot write {out}; use a path ending in .png in a writable folder")
    print(f"wrote {out} ({image.shape[1]} x {image.shape[0]} px)")
    return 0
