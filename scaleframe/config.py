"""Configuration: pydantic models, TOML in and out, ``--set section.field=value`` overrides.

A resolved configuration has

- core settings (:class:`CoreConfig`): the seed and the sections of the core runtime;
- one section per component kind (``[encoder]``, ``[value]``, ``[affordance]``, ``[novelty]``,
  ``[planner]``, ``[world]``, ``[method]``): ``name`` picks the component, the other keys are
  fields of that component's own config model.

Resolution order for each kind: the component's defaults, then the method's overrides (a
method names one component per kind), then the preset's section for that component, then the
TOML file, then ``--set``. The result is written back as TOML by :meth:`Config.to_toml`; reading
that back gives the same configuration.

A **preset** is named by the top-level key ``preset`` (``--set preset=quick``, ``scaleframe train
--preset quick``) and read from ``scaleframe/training/presets/NAME.toml``: its core sections
(``[train]``) apply as written, its ``[KIND.NAME]`` sections only to the component NAME when it is
the one selected for KIND, so one preset serves every method. Every key of a section that applies
must exist, as everywhere. The resolved config holds the preset's values, not its name.

A key that moved (:data:`MOVED_KEYS`: ``navigation.success_radius_m`` is ``world.goal_radius``,
``collect.behaviour`` is ``world.behaviour``) is read into its new place, so old files still load.
A key that no longer means anything is read by its model's own validator, as its old default or
refused in one line naming what replaced it: any model's ``retired_fields``
(:mod:`scaleframe.retired`; the map's, a component's such as the Scout's ``world.behaviour``).
A method that takes recovery or the novelty term away sets ``recovery.enabled`` or
``recovery.weight_novelty``, the one setting deployment reads for each.

Every mistake is a :class:`scaleframe.errors.ConfigError` with one line naming the key, the value
and what is expected; unknown keys come with the nearest valid name.
"""

from __future__ import annotations

import difflib
import tomllib
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w
from pydantic import BaseModel, ConfigDict, ValidationError

from scaleframe.components import ComponentInfo, MethodConfig
from scaleframe.controller_extras import ModelsGround
from scaleframe.data.config import CollectConfig
from scaleframe.errors import ConfigError, PluginError
from scaleframe.evaluation.config import EvalConfig
from scaleframe.kinds import get_kind, kind_names, kinds
from scaleframe.navigation.config import MapConfig, NavigationConfig, RecoveryConfig
from scaleframe.plugins import ScaleframePluginManager
from scaleframe.retired import retired_fields
from scaleframe.training.config import TrainConfig, preset_path, read_preset

#: the top-level key that names a preset (``scaleframe/training/presets/NAME.toml``)
PRESET_KEY = "preset"


class CoreConfig(BaseModel):
    """Settings of the core runtime (not of any one component)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    seed: int = 0  # every random choice of a run derives from this
    train: TrainConfig = TrainConfig()  # the [train] section: how Algorithm 1 runs
    collect: CollectConfig = CollectConfig()  # [collect]: scaleframe collect
    map: MapConfig = MapConfig()  # [map]: building the topological map
    navigation: NavigationConfig = NavigationConfig()  # [navigation]: localization and driving
    recovery: RecoveryConfig = RecoveryConfig()  # [recovery]: the cost and horizon of Algorithm 2
    eval: EvalConfig = EvalConfig()  # [eval]: the fixed trials of scaleframe eval / ablate


@dataclass(frozen=True)
class Selection:
    """The component chosen for one kind, with its validated config."""

    kind: str
    name: str
    config: BaseModel
    info: ComponentInfo


@dataclass(frozen=True)
class Config:
    """A fully resolved configuration."""

    core: CoreConfig
    components: dict[str, Selection]

    def __getitem__(self, kind: str) -> Selection:
        if kind not in self.components:
            raise ConfigError(f"no {kind} is configured; set {kind}.name (see `scaleframe plugins`)")
        return self.components[kind]

    def __contains__(self, kind: str) -> bool:
        return kind in self.components

    def build(self, kind: str) -> Any:
        """Build the component of ``kind`` with its resolved config; one that lacks a member of its
        kind's protocol (:mod:`scaleframe.kinds`) is refused in one line naming them."""
        selection = self[kind]
        component = selection.info.build(selection.config)
        declared = get_kind(kind)
        missing = [] if declared is None else declared.missing(component)
        if missing:
            protocol = (declared.protocol or "").replace(":", ".")
            raise PluginError(f"{kind} {selection.name!r} (plugin {selection.info.plugin}) lacks "
                              f"{', '.join(missing)} ({protocol}); implement them")
        return component

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = _drop_none(self.core.model_dump(mode="json"))
        for kind in kind_names():
            if kind in self.components:
                sel = self.components[kind]
                out[kind] = {"name": sel.name, **_drop_none(sel.config.model_dump(mode="json"))}
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


def _drop_none(value: Any) -> Any:
    # TOML has no null: a None is written as an absent key, which reads back as the default.
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


# ------------------------------------------------------------------------------------------------
# Reading: TOML files and --set overrides into one nested dict
# ------------------------------------------------------------------------------------------------


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML config file; a missing or malformed file is a one-line ConfigError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist; check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


def parse_value(text: str) -> Any:
    """A --set value: TOML syntax when it parses (1, 0.5, true, [1, 2], "x"), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_override(item: str) -> tuple[list[str], Any]:
    """``"section.field=value"`` -> (["section", "field"], value)."""
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set world.scale=0.2")
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError(f"--set {item!r}: {key!r} is not a dotted key like world.scale")
    return parts, parse_value(value.strip())


def merge(base: dict[str, Any], path: list[str], value: Any) -> None:
    """Set ``base[path[0]]...[path[-1]] = value``, creating tables on the way."""
    node = base
    for i, part in enumerate(path[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            where = ".".join(path[: i + 1])
            raise ConfigError(f"config key {where} is a value, not a section; cannot set "
                              f"{'.'.join(path)}")
        node = child
    node[path[-1]] = value


def raw_config(
    files: Iterable[str | Path] = (), overrides: Iterable[str] = (), selections:
    Mapping[str, str | None] | None = None
) -> dict[str, Any]:
    """Merge TOML files (in order), then ``--set`` items, then ``--KIND NAME`` selections."""
    raw: dict[str, Any] = {}
    for path in files:
        for key, value in _flatten(read_toml(path)):
            merge(raw, key, value)
    for item in overrides:
        key, value = parse_override(item)
        merge(raw, key, value)
    for kind, name in (selections or {}).items():
        if name is not None:
            merge(raw, [kind, "name"], name)
    return raw


def _flatten(tree: Mapping[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[list[str], Any]]:
    out: list[tuple[list[str], Any]] = []
    for key, value in tree.items():
        if isinstance(value, Mapping) and value and not _is_free_table(prefix + (key,)):
            out += _flatten(value, prefix + (key,))
        else:
            out.append(([*prefix, key], value))
    return out


def _is_free_table(path: tuple[str, ...]) -> bool:
    # method.components / method.overrides are dict-valued fields, not sections
    return len(path) == 2 and path[0] == "method"


# ------------------------------------------------------------------------------------------------
# Resolving: validate against the core model and the selected components' models
# ------------------------------------------------------------------------------------------------


#: settings that moved, old key -> new key. An old file (a bundle's config.toml, say) or ``--set``
#: item is read into the new key when the selected component has it (and dropped when it does not:
#: a real robot has no goal radius); both set, to different values, is an error
MOVED_KEYS: dict[tuple[str, str], tuple[str, str]] = {
    ("navigation", "success_radius_m"): ("world", "goal_radius"),  # the one goal radius is the world's
    ("collect", "behaviour"): ("world", "behaviour"),  # the simulated teleoperator is the world's
}


def _take_moved(raw: dict[str, Any]) -> dict[tuple[str, str], tuple[tuple[str, str], Any]]:
    """Pop the moved keys out of ``raw`` (copying the sections it changes): new key -> (old, value)."""
    moved = {}
    for old, new in MOVED_KEYS.items():
        section = raw.get(old[0])
        if isinstance(section, Mapping) and old[1] in section:
            section = dict(section)
            moved[new] = (old, section.pop(old[1]))
            raw[old[0]] = section
    return moved


def _put_moved(kind: str, values: dict[str, Any], model: type[BaseModel],
               moved: Mapping[tuple[str, str], tuple[tuple[str, str], Any]]) -> None:
    for (new_kind, field), ((old_kind, old_field), value) in moved.items():
        if new_kind != kind or field not in model.model_fields:
            continue
        if field in values and values[field] != value:
            raise ConfigError(f"config key {old_kind}.{old_field} is now {kind}.{field}, and both are set "
                              f"({value!r} and {values[field]!r}); keep {kind}.{field} only")
        values.setdefault(field, value)


def _method_core(method: MethodConfig | None, name: str, models_ground: bool
                 ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The core sections' values ``method`` sets (under the configuration's) and those it takes away
    (over it), checked to name core sections. The method's ground gate
    (``navigation.lost_ground_quantile``) needs a controller that models the ground: with another
    it is not set."""
    if method is None:
        return {}, {}
    sections = set(CoreConfig.model_fields)
    for key in (*method.overrides, *method.takes_away):
        if key not in sections and get_kind(key) is None:
            raise ConfigError(f"method {name!r} sets {key!r}, which is neither a core section nor a kind of "
                              "component")
    for key in method.takes_away:
        if key not in sections:
            raise ConfigError(f"method {name!r} takes away {key!r}: takes_away names core sections only")
    sets = {k: dict(v) for k, v in method.overrides.items() if k in sections}
    if not models_ground and "lost_ground_quantile" in sets.get("navigation", {}):
        sets["navigation"].pop("lost_ground_quantile")
    return sets, {k: dict(v) for k, v in method.takes_away.items()}


def resolve(raw: Mapping[str, Any], pm: ScaleframePluginManager) -> Config:
    """Validate a merged raw config into a :class:`Config`; ConfigError on any mistake."""
    raw = dict(raw)
    moved = _take_moved(raw)
    preset = _Preset(raw.pop(PRESET_KEY, None), pm)
    names = kind_names()
    clash = sorted(set(names) & set(CoreConfig.model_fields))
    if clash:
        raise ConfigError(f"component kind {clash[0]!r} has the name of a core section; declare the kind "
                          "under another name (scaleframe.kinds.declare_kind)")
    core_raw = {k: v for k, v in raw.items() if k not in names}
    _check_unknown(core_raw, CoreConfig, (), pm)
    try:
        core = CoreConfig(**_layered(preset.core, core_raw))
    except ValidationError as exc:
        raise _validation_error(exc, CoreConfig, ()) from None

    components: dict[str, Selection] = {}
    method_cfg: MethodConfig | None = None
    for declared in kinds():
        kind = declared.name
        section = raw.get(kind, {})
        if not isinstance(section, dict):
            section = {"name": section}  # `method = "scale"` is short for [method] name = "scale"
        fields = {k: v for k, v in section.items() if k != "name"}
        explicit = section.get("name")
        from_method = method_cfg.components.get(kind) if method_cfg else None
        name = explicit or from_method
        if name is None and declared.default is not None and declared.default in pm.names(kind):
            name = declared.default
        if name is None:
            if fields:
                choices = ", ".join(pm.names(kind)) or "none installed"
                raise ConfigError(f"{kind}.{next(iter(fields))} is set but no {kind} is selected; "
                                  f"set {kind}.name (available: {choices})")
            continue
        if not isinstance(name, str):
            raise ConfigError(f"config field {kind}.name = {name!r}: expected a component name "
                              "(string)")
        try:
            info = pm.get(kind, name)
        except PluginError as exc:
            raise ConfigError(f"config field {kind}.name: {exc}") from None
        model = info.component.config
        values: dict[str, Any] = {}
        if method_cfg is not None and (explicit is None or explicit == from_method):
            values.update(method_cfg.overrides.get(kind, {}))
        values.update(preset.fields(kind, name, model))
        values.update(fields)
        _put_moved(kind, values, model, moved)
        _check_unknown(values, model, (kind,), pm)
        try:
            config = model(**values)
        except ValidationError as exc:
            raise _validation_error(exc, model, (kind,)) from None
        components[kind] = Selection(kind, name, config, info)
        if kind == "method":
            assert isinstance(config, MethodConfig)
            for other in config.components:
                if other not in names or other == "method":
                    raise ConfigError(f"method {name!r} names a component of unknown kind {other!r}")
            method_cfg = config
    controller = components.get("controller")
    factory = None if controller is None else controller.info.component.factory
    # a controller that models the ground: its factory is a class implementing ModelsGround
    models_ground = isinstance(factory, type) and issubclass(factory, ModelsGround)
    method_name = components["method"].name if "method" in components else ""
    sets, takes_away = _method_core(method_cfg, method_name, models_ground)
    if sets or takes_away:  # the method's values under the preset's and the user's; what it takes away over
        try:
            core = CoreConfig(**_layered(_layered(_layered(sets, preset.core), core_raw), takes_away))
        except ValidationError as exc:
            raise ConfigError(f"method {method_name!r}: {_validation_error(exc, CoreConfig, ())}") from None
    return Config(core, components)


class _Preset:
    """The preset named by the config's ``preset`` key (none: an empty one), checked as it applies."""

    def __init__(self, name: Any, pm: ScaleframePluginManager) -> None:
        self.name, self.pm = name, pm
        tables = read_preset(name) if name is not None else {}
        names = kind_names()
        self.core = {k: v for k, v in tables.items() if k not in names}
        self.kinds: dict[str, dict[str, Any]] = {k: v for k, v in tables.items() if k in names}
        self._checked(lambda: _check_unknown(self.core, CoreConfig, (), pm))
        for kind, sections in self.kinds.items():
            tables = sections.items() if isinstance(sections, dict) else [("", None)]
            for key, section in tables:
                if not isinstance(section, dict):
                    raise ConfigError(f"preset {name} ({preset_path(name)}): {'.'.join((kind, key)).strip('.')} is "
                                      f"a value; a preset sets a component's fields in a section [{kind}.COMPONENT]")

    def _checked(self, check: Any) -> None:
        try:
            check()
        except ConfigError as exc:
            raise ConfigError(f"preset {self.name} ({preset_path(self.name)}): {exc}") from None

    def fields(self, kind: str, name: str, model: type[BaseModel]) -> dict[str, Any]:
        """The preset's section ``[kind.name]`` (empty when it has none), every key a field of ``model``."""
        section = self.kinds.get(kind, {}).get(name, {})
        self._checked(lambda: _check_unknown(section, model, (kind,), self.pm))
        return dict(section)


def _layered(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``, table by table (a preset's ``[train]`` under the user's ``[train]``)."""
    out = dict(base)
    for key, value in top.items():
        below = out.get(key)
        out[key] = _layered(below, value) if isinstance(below, Mapping) and isinstance(value, Mapping) else value
    return out


def load_config(
    pm: ScaleframePluginManager,
    files: Iterable[str | Path] = (),
    overrides: Iterable[str] = (),
    selections: Mapping[str, str | None] | None = None,
) -> Config:
    """Files, overrides and ``--KIND NAME`` selections -> a resolved :class:`Config`."""
    return resolve(raw_config(files, overrides, selections), pm)


def valid_keys(pm: ScaleframePluginManager) -> list[str]:
    """Every dotted key a config may set, for suggestions (component fields of every component)."""
    keys = [PRESET_KEY, *_model_keys(CoreConfig, ())]
    for kind in kind_names():
        keys.append(f"{kind}.name")
        for info in pm.components(kind):
            keys += _model_keys(info.component.config, (kind,))
    return sorted(set(keys))


def _model_keys(model: type[BaseModel], prefix: tuple[str, ...]) -> list[str]:
    keys = []
    for name, field in model.model_fields.items():
        sub = _submodel(field.annotation)
        if sub is not None:
            keys += _model_keys(sub, prefix + (name,))
        else:
            keys.append(".".join(prefix + (name,)))
    return keys


def _submodel(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _check_unknown(
    values: Mapping[str, Any],
    model: type[BaseModel],
    prefix: tuple[str, ...],
    pm: ScaleframePluginManager,
) -> None:
    for key, value in values.items():
        path = prefix + (key,)
        field = model.model_fields.get(key)
        if field is None and key in retired_fields(model):
            continue  # the model's own validator reads it as its old default or refuses it
        if field is None:
            dotted = ".".join(path)
            if isinstance(value, Mapping) and value:
                dotted = ".".join(_flatten(value, path)[0][0])  # name the whole key as given
            raise ConfigError(_unknown_message(dotted, model, prefix, pm))
        sub = _submodel(field.annotation)
        if sub is not None and isinstance(value, Mapping):
            _check_unknown(value, sub, path, pm)


def _unknown_message(
    dotted: str,
    model: type[BaseModel],
    prefix: tuple[str, ...],
    pm: ScaleframePluginManager,
) -> str:
    here = [".".join(prefix + (f,)) for f in model.model_fields]
    if prefix and get_kind(prefix[0]) is not None:
        here.append(f"{prefix[0]}.name")
        kind, field = prefix[0], dotted.split(".")[1] if dotted.count(".") == 1 else None
        owners = [info.name for info in pm.components(kind) if field in info.component.config.model_fields]
        selected = [info.name for info in pm.components(kind) if info.component.config is model]
        if field is not None and owners and selected:  # a field of another component of the kind
            return (f"config key {dotted} is not a field of {kind} {selected[0]!r} (it is one of "
                    f"{', '.join(repr(o) for o in owners[:4])}); select that {kind} (--set {kind}.name=NAME), "
                    f"or leave the key out")
    candidates = here + valid_keys(pm)
    close = difflib.get_close_matches(dotted, candidates, n=1, cutoff=0.6)
    if not close:  # try the last part alone: `world.scal` -> `world.scale`
        tails = {c.rsplit(".", 1)[-1]: c for c in here}
        near = difflib.get_close_matches(dotted.rsplit(".", 1)[-1], list(tails), n=1, cutoff=0.6)
        close = [tails[near[0]]] if near else []
    hint = f"; did you mean {close[0]}?" if close else (
        f"; valid keys here: {', '.join(sorted(here))}" if prefix else
        f"; valid sections and keys: {', '.join(sorted(set(kind_names()) | set(model.model_fields) | {PRESET_KEY}))}")
    return f"unknown config key {dotted}{hint}"


def _validation_error(exc: ValidationError, model: type[BaseModel], prefix: tuple[str, ...]
                      ) -> ConfigError:
    err = exc.errors()[0]
    loc = [str(p) for p in err["loc"]]
    dotted = ".".join(prefix + tuple(loc))
    expected = _annotation_at(model, loc)
    got = err.get("input")
    shown = f"{got!r} ({type(got).__name__})" if "input" in err else "nothing"
    message = err["msg"][0].lower() + err["msg"][1:]
    return ConfigError(f"config field {dotted}: got {shown}, expected {expected}: {message}")


def _annotation_at(model: type[BaseModel], loc: list[str]) -> str:
    current: Any = model
    annotation: Any = None
    for part in loc:
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            break
        annotation = fields[part].annotation
        current = _submodel(annotation)
    if annotation is None:
        return "a valid value"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")
