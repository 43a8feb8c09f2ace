"""The ``scaleframe`` command line.

Each sub-command lives in its own module under :mod:`scaleframe.commands` with
``register(subparsers)``, which adds its parser and sets ``handler`` to a function
``handler(args, pm) -> int``. A :class:`scaleframe.errors.ScaleframeError` anywhere becomes one
line on stderr and its exit code (``--debug`` adds the traceback); Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import difflib
import functools
import re
import sys
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from scaleframe import __version__
from scaleframe.commands import COMMANDS
from scaleframe.errors import ScaleframeError
from scaleframe.plugins import PluginLoadWarning, load_plugins, set_plugin_manager


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (exit 2) instead of usage + error,
    with the nearest valid name where one was misspelt, and the help of the command it was given to."""

    def error(self, message: str) -> NoReturn:  # type: ignore[override]
        choice = re.match(r"argument (\S+): invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if choice:
            given, valid = choice.group(2), re.findall(r"'([^']*)'", choice.group(3))
            message += _nearest(given, valid)
        self.exit(2, f"{self.prog}: {message} (see `{self.prog} --help`)\n")

    def parse_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                   namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        """As argparse, but an unknown option is reported by the (sub)command it was given to,
        with its nearest option: ``scaleframe run: unrecognized argument --planer: did you mean
        --planner? (see `scaleframe run --help`)``."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            chain = _command_chain(self, parsed)
            unknown = next((e for e in extras if e.startswith("-")), extras[0])
            if unknown.startswith("-"):
                flag = unknown.split("=", 1)[0]
                # the innermost command's options first; then those of the commands around it
                for command in reversed(chain):
                    near = _nearest(flag, [o for a in command._actions for o in a.option_strings if o.startswith("--")])
                    if near:
                        command.error(f"unrecognized argument {flag}{near}")
                chain[-1].error(f"unrecognized argument {flag}")
            chain[-1].error(f"unrecognized argument{'s' if len(extras) > 1 else ''}: {' '.join(extras)}")
        return parsed


def _nearest(given: str, valid: Sequence[str]) -> str:
    """``: did you mean X?`` for the valid name nearest a misspelt one, or nothing when none is near."""
    near = difflib.get_close_matches(given, list(valid), n=1, cutoff=0.6)
    return f": did you mean {near[0]}?" if near else ""


def _command_chain(parser: argparse.ArgumentParser, parsed: argparse.Namespace) -> list[argparse.ArgumentParser]:
    """The parsers of the (sub)commands ``parsed`` chose, outermost first (``scaleframe``,
    ``scaleframe map``, ``scaleframe map info``)."""
    chain = [parser]
    while True:
        subparsers = [a for a in chain[-1]._actions if isinstance(a, argparse._SubParsersAction)]
        chosen = next((a.choices[getattr(parsed, a.dest)] for a in subparsers
                       if getattr(parsed, a.dest, None) in a.choices), None)
        if chosen is None:
            return chain
        chain.append(chosen)



def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="scaleframe", description="Self-correcting image-goal visual navigation.")
    parser.add_argument("--version", action="version", version=f"scaleframe {__version__}")
    parser.add_argument(
        "--disable-plugin", action="append", default=[], metavar="NAME",
        help="do not load the plugin with this entry-point name (repeatable)")
    parser.add_argument("--debug", action="store_true",
                        help="with an error, print its traceback (and its cause's) as well as the one line")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for register in COMMANDS:
        register(sub)
    return parser


_default_format = warnings.formatwarning


@functools.cache
def _our_roots() -> tuple[str, ...]:
    """The folders of scaleframe's own packages (core, plugins, worlds), as given and resolved."""
    import importlib.util

    roots: list[str] = []
    for package in ("scaleframe", "scaleframe_plugins", "scaleframe_worlds"):
        spec = importlib.util.find_spec(package)
        for root in (spec.submodule_search_locations or []) if spec else []:
            roots += [str(root), str(Path(root).resolve())]
    return tuple(roots)


def _ours(filename: str) -> bool:
    """Whether a warning was raised in scaleframe's own code (core, plugins or worlds)."""
    return str(filename).startswith(_our_roots())


def _format_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ANN001
    """scaleframe's own warnings as one line; everyone else's as Python prints them."""
    if issubclass(category, PluginLoadWarning) or _ours(filename):
        return f"scaleframe: warning: {message}\n"
    return _default_format(message, category, filename, lineno, line)


#: options whose value may start with a minus sign (a pose such as -99.3,16.4,0.2)
SIGNED_VALUES = ("--start", "--goal")


def _join_signed_values(argv: list[str]) -> list[str]:
    """``--start -99.3,16.4,0.2`` -> ``--start=-99.3,16.4,0.2``: argparse would take the value for
    an option, since only plain negative numbers are recognised as values."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in SIGNED_VALUES and i + 1 < len(argv) and argv[i + 1][:1] == "-" and \
                argv[i + 1][1:2].replace(".", "0").isdigit():
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(_join_signed_values(list(sys.argv[1:] if argv is None else argv)))
    except SystemExit as exc:  # a bad command line (one line printed, 2) or --help / --version (0)
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 2
    previous_format, warnings.formatwarning = warnings.formatwarning, _format_warning
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", PluginLoadWarning)
            pm = load_plugins(disabled=args.disable_plugin)
        set_plugin_manager(pm)
        return int(args.handler(args, pm) or 0)
    except ScaleframeError as exc:
        if args.debug:
            traceback.print_exception(exc, file=sys.stderr)
        print(f"scaleframe: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("scaleframe: interrupted", file=sys.stderr)
        return 130
    finally:
        set_plugin_manager(None)
        warnings.formatwarning = previous_format


if __name__ == "__main__":
    sys.exit(main())
