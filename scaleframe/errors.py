"""Errors that reach a user as one line and a non-zero exit, never as a traceback."""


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
