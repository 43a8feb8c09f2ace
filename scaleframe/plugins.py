"""The plugin manager: built-in and third-party plugins load through one entry-point group.

Every distribution (scaleframe itself included) declares its plugins in the entry-point group
``scaleframe``. Loading is tolerant: a plugin that fails to import is reported with a warning and
skipped, and the others load. Two components with the same kind and name are an error that names
both providers.

Switches:

- ``SCALEFRAME_DISABLE_PLUGIN_AUTOLOAD=1``: load only scaleframe's own plugins, plus those named
  in ``SCALEFRAME_PLUGINS`` (comma-separated entry-point names).
- ``--disable-plugin NAME`` on the command line (``disabled=`` here): skip that entry point.
"""

from __future__ import annotations

import importlib.metadata
import os
import warnings
from collections.abc import Iterable
from typing import Any

import pluggy

from scaleframe import hookspecs
from scaleframe.components import Component, ComponentInfo
from scaleframe.errors import PluginError
from scaleframe.kinds import kind_names

ENTRY_POINT_GROUP = "scaleframe"
DISTRIBUTION = "scaleframe"
AUTOLOAD_ENV = "SCALEFRAME_DISABLE_PLUGIN_AUTOLOAD"
EXPLICIT_ENV = "SCALEFRAME_PLUGINS"


class PluginLoadWarning(UserWarning):
    """A plugin could not be loaded; the others were."""


def _env_flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def _entry_points() -> list[importlib.metadata.EntryPoint]:
    seen: set[tuple[str, str]] = set()
    found = []
    # the same distribution can be visible twice on sys.path (e.g. an editable install)
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if (ep.name, ep.value) not in seen:
            seen.add((ep.name, ep.value))
            found.append(ep)
    return sorted(found, key=lambda ep: ep.name)


def _is_builtin(ep: importlib.metadata.EntryPoint) -> bool:
    dist = getattr(ep, "dist", None)
    return dist is not None and dist.metadata["Name"] == DISTRIBUTION


class ScaleframePluginManager:
    """A pluggy PluginManager with the scaleframe hookspecs and a component registry."""

    def __init__(self, pm: pluggy.PluginManager) -> None:
        self.pm = pm
        self.hook = pm.hook
        self.failed: dict[str, str] = {}  # plugin name -> "ExceptionType: message"
        self._components: dict[tuple[str, str], ComponentInfo] | None = None

    # -- registration ------------------------------------------------------------------------

    def register(self, plugin: object, name: str | None = None) -> str:
        """Register a plugin object (module or instance); returns its name."""
        registered = self.pm.register(plugin, name=name)
        if registered is None:
            raise PluginError(f"plugin {name!r} is already registered")
        self.pm.check_pending()
        self._components = None
        return registered

    def unregister(self, name: str) -> None:
        self.pm.unregister(name=name)
        self._components = None

    def plugin_names(self) -> list[str]:
        return sorted(name for name, _ in self.pm.list_name_plugin())

    # -- components --------------------------------------------------------------------------

    def _collect(self) -> dict[tuple[str, str], ComponentInfo]:
        found: dict[tuple[str, str], ComponentInfo] = {}
        for impl in self.pm.hook.scaleframe_components.get_hookimpls():
            plugin = impl.plugin
            module = getattr(plugin, "__name__", None) or type(plugin).__module__
            try:
                provided = impl.function() or []
            except Exception as exc:  # noqa: BLE001 - e.g. a Component with a config that is not pydantic
                raise PluginError(f"plugin {impl.plugin_name!r} ({module}): scaleframe_components() raised "
                                  f"{type(exc).__name__}: {exc}; pass --disable-plugin {impl.plugin_name} "
                                  "to run without it") from exc
            for component in provided:
                if not isinstance(component, Component):
                    raise PluginError(
                        f"plugin {impl.plugin_name!r} ({module}) returned {component!r} from "
                        "scaleframe_components; return scaleframe.Component objects"
                    )
                key = (component.kind, component.name)
                info = ComponentInfo(component, impl.plugin_name, module)
                if key in found:
                    other = found[key]
                    raise PluginError(
                        f"{component.kind} {component.name!r} is provided twice: by plugin "
                        f"{other.plugin!r} ({other.module}) and by plugin {info.plugin!r} "
                        f"({info.module}); uninstall one or pass --disable-plugin with its name"
                    )
                found[key] = info
        return dict(sorted(found.items()))

    def components(self, kind: str | None = None) -> list[ComponentInfo]:
        """Every registered component (of one kind, if given), sorted by kind and name."""
        if self._components is None:
            self._components = self._collect()
        return [c for (k, _), c in self._components.items() if kind is None or k == kind]

    def names(self, kind: str) -> list[str]:
        return [c.name for c in self.components(kind)]

    def get(self, kind: str, name: str) -> ComponentInfo:
        """The component of ``kind`` called ``name``; a clear error listing the choices if none."""
        if kind not in kind_names():
            raise PluginError(f"unknown component kind {kind!r}; kinds are {', '.join(kind_names())}")
        self.components()
        assert self._components is not None
        info = self._components.get((kind, name))
        if info is None:
            choices = ", ".join(self.names(kind)) or "none installed"
            raise PluginError(f"no {kind} named {name!r}; available: {choices}")
        return info

    def build(self, kind: str, name: str, config: Any = None) -> Any:
        """Build component ``name`` of ``kind`` with ``config`` (its defaults when None)."""
        return self.get(kind, name).build(config)


def load_plugins(
    disabled: Iterable[str] = (),
    autoload: bool | None = None,
    extra: Iterable[tuple[str, object]] = (),
) -> ScaleframePluginManager:
    """Build the plugin manager from the entry-point group ``scaleframe``.

    disabled: entry-point names to skip (``--disable-plugin``).
    autoload: load third-party plugins; default: unless ``SCALEFRAME_DISABLE_PLUGIN_AUTOLOAD`` is
              set, in which case only scaleframe's own and those named in ``SCALEFRAME_PLUGINS``.
    extra:    ``(name, plugin)`` pairs to register as well (tests, embedding applications).

    A plugin that raises on import is skipped with a :class:`PluginLoadWarning` naming it and the
    exception; its name is kept in ``manager.failed``.
    """
    disabled = set(disabled)
    if autoload is None:
        autoload = not _env_flag(AUTOLOAD_ENV)
    explicit = {n.strip() for n in os.environ.get(EXPLICIT_ENV, "").split(",") if n.strip()}

    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    manager = ScaleframePluginManager(pm)
    entry_points = _entry_points()
    for ep in entry_points:
        if ep.name in disabled:
            continue
        if not (autoload or _is_builtin(ep) or ep.name in explicit):
            continue
        try:
            plugin = ep.load()
        except Exception as exc:  # noqa: BLE001 - any import failure must not stop the others
            manager.failed[ep.name] = f"{type(exc).__name__}: {exc}"
            warnings.warn(
                f"scaleframe plugin {ep.name!r} ({ep.value}) failed to load and was skipped: "
                f"{type(exc).__name__}: {exc}",
                PluginLoadWarning,
                stacklevel=2,
            )
            continue
        if pm.is_registered(plugin) or pm.get_plugin(ep.name) is not None:
            continue
        _register_checked(pm, plugin, ep.name)
    for name, plugin in extra:
        if name not in disabled:
            _register_checked(pm, plugin, name)
    known = {ep.name for ep in entry_points} | {name for name, _ in extra}
    for name in sorted(disabled - known):
        warnings.warn(f"--disable-plugin {name}: no plugin has that name, nothing was disabled; plugin names: "
                      f"{', '.join(sorted(known))}", PluginLoadWarning, stacklevel=2)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        name = pm.get_name(exc.plugin) or repr(exc.plugin)
        raise PluginError(f"plugin {name!r} implements an unknown hook: {exc}") from exc
    return manager


def _register_checked(pm: pluggy.PluginManager, plugin: object, name: str) -> None:
    try:
        pm.register(plugin, name=name)
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"plugin {name!r} has an invalid hook implementation: {exc}") from exc
    except ValueError as exc:  # the same object or name registered twice
        raise PluginError(f"plugin {name!r} cannot be registered: {exc}") from exc


_default: ScaleframePluginManager | None = None


def get_plugin_manager() -> ScaleframePluginManager:
    """The process-wide plugin manager with default settings, built on first use."""
    global _default
    if _default is None:
        _default = load_plugins()
    return _default


def set_plugin_manager(manager: ScaleframePluginManager | None) -> None:
    """Replace (or with None, reset) the process-wide plugin manager; the CLI does this."""
    global _default
    _default = manager
