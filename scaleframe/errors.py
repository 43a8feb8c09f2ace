"""Errors that reach a user as one line and a non-zero exit, never as a traceback."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


class ScaleframeError(Exception):
    """A mistake the user can fix: the message names what is wrong and how to fix it.

    The command line prints ``scaleframe: <message>`` on stderr and exits with ``exit_code``.
    """

    exit_code = 1


class ConfigError(ScaleframeError):
    """A configuration field, file or command-line value is wrong (exit code 2)."""

    exit_code = 2


class PluginError(ScaleframeError):
    """The installed plugins cannot be combined, e.g. two provide the same component."""

    exit_code = 2


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (HDF5's may span several); its type where it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__


def read_json_object(path: Path, error: type[ScaleframeError], damaged: str) -> dict[str, Any]:
    """The JSON object in ``path``; ``error`` in one line (``damaged``: what to do about it) when the
    file cannot be read or holds anything else."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:  # UnicodeDecodeError is a ValueError
        raise error(f"{path} cannot be read ({one_line(exc)}); {damaged}") from None
    if not isinstance(value, dict):
        raise error(f"{path} holds {type(value).__name__}, not a JSON object; {damaged}")
    return value
