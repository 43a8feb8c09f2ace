"""The ``scaleframe`` command line.

Each sub-command lives in its own module under :mod:`scaleframe.commands` with
``register(subparsers)``, which adds its parser and sets ``handler`` to a function
``handler(args, pm) -> int``. A :class:`scaleframe.errors.ScaleframeError` anywhere becomes one
line on stderr and its exit code; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from typing import NoReturn

from scaleframe import __version__
from scaleframe.commands import COMMANDS
from scaleframe.errors import ScaleframeError
from scaleframe.plugins import PluginLoadWarning, load_plugins, set_plugin_manager


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (exit 2) instead of usage + error."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message} (see `{self.prog} --help`)\n")




def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="scaleframe", description="Self-correcting image-goal visual navigation.")
    parser.add_argument("--version", action="version", version=f"scaleframe {__version__}")
    parser.add_argument(
        "--disable-plugin", action="append", default=[], metavar="NAME",
        help="do not load the plugin with this entry-point name (repeatable)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for register in COMMANDS:
        register(sub)
    return parser


def _format_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ANN001
    return f"scaleframe: warning: {message}\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    warnings.formatwarning = _format_warning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", PluginLoadWarning)
            pm = load_plugins(disabled=args.disable_plugin)
        set_plugin_manager(pm)
        return int(args.handler(args, pm) or 0)
    except ScaleframeError as exc:
        print(f"scaleframe: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("scaleframe: interrupted", file=sys.stderr)
        return 130
    finally:
        set_plugin_manager(None)


if __name__ == "__main__":
    sys.exit(main())
