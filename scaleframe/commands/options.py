"""Command-line options shared by the commands that read a configuration."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path

from scaleframe.config import Config, load_config
from scaleframe.errors import ConfigError
from scaleframe.kinds import shorthand_kinds
from scaleframe.plugins import ScaleframePluginManager


def add_config_options(parser: argparse.ArgumentParser, kinds: tuple[str, ...] | None = None) -> None:
    """``--config FILE``, ``--set KEY=VALUE`` and ``--KIND NAME`` for the given kinds (None: every
    kind with a shorthand, :func:`scaleframe.kinds.shorthand_kinds`)."""
    parser.add_argument("--config", action="append", default=[], metavar="FILE",
                        help="TOML config file (repeatable; later files win)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="set",
                        help="override one field, e.g. --set world.scale=0.2 (repeatable)")
    for kind in shorthand_kinds() if kinds is None else kinds:
        parser.add_argument(f"--{kind}", metavar="NAME", dest=f"select_{kind}",
                            help=f"the {kind} component to use (short for --set {kind}.name=NAME)")


def config_from_args(args: argparse.Namespace, pm: ScaleframePluginManager) -> Config:
    selections = {k: getattr(args, f"select_{k}", None) for k in shorthand_kinds()}
    return load_config(pm, files=args.config, overrides=args.set, selections=selections)


def count(minimum: int) -> Callable[[str], int]:
    """An argparse ``type`` for a whole number of at least ``minimum`` (a bad one is one line, exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is less than {minimum}; give {minimum} or more")
        return value

    parse.__name__ = f"whole number >= {minimum}"
    return parse


def check_output(path: str | Path | None, flag: str = "--out", folder: bool = False) -> Path | None:
    """Refuse an output path that cannot be written, before any work starts: a ConfigError naming
    the flag when a parent is a regular file or not writable, or when the path exists as the wrong
    kind (a folder where a file is written, or a file where a folder is). ``None`` passes."""
    if path is None:
        return None
    out = Path(path)
    if out.exists():
        if folder and not out.is_dir():
            raise ConfigError(f"{flag} {out}: exists and is a file, not a folder; choose another path")
        if not folder and out.is_dir():
            raise ConfigError(f"{flag} {out}: is a folder; give a file name")
    parent = out if folder and out.is_dir() else out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError(f"{flag} {out}: {parent} is a file, not a folder; choose another path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {out}: the folder {parent} is not writable; choose another path")
    return out
