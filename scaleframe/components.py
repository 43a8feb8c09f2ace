"""What a plugin contributes: named, typed components of a fixed set of kinds.

A component is a recipe: a pydantic model of its settings and a factory that turns validated
settings into the object (an encoder, a planner, a world, ...). The factory receives only its own
config; everything the object needs at run time comes through the methods of its protocol in
:mod:`scaleframe.interfaces`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, ConfigDict, model_validator

from scaleframe.kinds import kind_names

#: a component kind's name: one of :func:`scaleframe.kinds.kind_names` (declared in :mod:`scaleframe.kinds`)
Kind = str


class ComponentConfig(BaseModel):
    """Base for a component's settings: unknown fields are errors, values are re-validated on set."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)


#: the method fields of before a method's settings had one place: (the section and field they set,
#: their old default); an old config's value is read where it agrees with what the method now sets
OLD_METHOD_FIELDS: dict[str, tuple[str, str, Any]] = {
    "recovery": ("recovery", "enabled", True),
    "novelty_cost": ("recovery", "weight_novelty", True),
    "goal_lookup": ("navigation", "goal_lookup", "value"),
    "belief_likelihood": ("navigation", "belief_likelihood", "value"),
    "lost_ground_quantile": ("navigation", "lost_ground_quantile", None),
}

OLD_SECTIONS = {section for section, _, _ in OLD_METHOD_FIELDS.values()}


class MethodConfig(ComponentConfig):
    """Settings of a method: which component of each kind it uses, and what it sets of theirs and
    of the core's. This is the one place a method's defaults live (``scaleframe config show
    --method M`` marks them).

    ``components`` maps a kind to a component name, e.g. ``{"planner": "mppi"}``. ``overrides``
    maps a kind, or a core section, to field values, e.g. ``{"value": {"goal_embedding":
    "absolute"}}`` or ``{"navigation": {"goal_lookup": "place"}}``: a user's explicit choice (TOML,
    ``--set`` or a preset) wins over these. ``takes_away`` maps a core section to values a user's
    cannot bring back, for what the method does not have: ``{"recovery": {"enabled": False}}``.
    """

    components: dict[str, str] = {}
    overrides: dict[str, dict[str, Any]] = {}
    takes_away: dict[str, dict[str, Any]] = {}
    #: the config loader lets these through to :meth:`_old_fields` (scaleframe.retired)
    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {
        key: (default, f"set {section}.{field}") for key, (section, field, default) in OLD_METHOD_FIELDS.items()}

    @model_validator(mode="before")
    @classmethod
    def _old_fields(cls, data: Any) -> Any:
        """An old config's ``recovery``, ``novelty_cost``, ``goal_lookup``, ... (see
        :data:`OLD_METHOD_FIELDS`) is read where it says what the method now sets, and refused in one
        line naming the setting to use where it says otherwise."""
        if not isinstance(data, dict) or not set(data) & set(OLD_METHOD_FIELDS):
            return data
        out = dict(data)
        # an old config's overrides name kinds only: the method's own core sections join them
        overrides, takes_away = cls.model_fields["overrides"].default, cls.model_fields["takes_away"].default
        if isinstance(out.get("overrides"), dict):
            out["overrides"] = {**{k: v for k, v in overrides.items() if k in OLD_SECTIONS}, **out["overrides"]}
        for key, (section, field, default) in OLD_METHOD_FIELDS.items():
            if key not in out:
                continue
            value = out.pop(key)
            if isinstance(value, str) and value.strip().lower() in ("off", "none"):
                value = None
            if key in ("recovery", "novelty_cost"):
                taken = (takes_away.get(section) or {}).get(field)
                now = taken is None or (bool(taken) if key == "recovery" else float(taken) != 0.0)
            else:
                now = (overrides.get(section) or {}).get(field, default)
            if value != now:
                raise ValueError(f"method.{key} is no longer a setting: set {section}.{field} instead "
                                 f"(the method's own value is in method.overrides or method.takes_away)")
        return out


@runtime_checkable
class RuntimeSettings(Protocol):
    """A component's settings some of whose fields are the run's to set, not the bundle's (how the
    pose controller drives): ``runtime_fields`` names them. Settings without it have none."""

    runtime_fields: ClassVar[tuple[str, ...]]


def runtime_fields(config: type[BaseModel]) -> tuple[str, ...]:
    """The fields of the settings class ``config`` that are the run's to set (:class:`RuntimeSettings`)."""
    return tuple(config.runtime_fields) if isinstance(config, RuntimeSettings) else ()


def method_composition(config: MethodConfig) -> MethodConfig:
    """The factory of every ``method`` component: a method is a composition, its config is all the
    core reads, and the core never builds it (``Component("method", name, Config, method_composition)``)."""
    return config


@dataclass(frozen=True)
class Component:
    """One component a plugin provides.

    kind:        a declared kind (:func:`scaleframe.kinds.kind_names`).
    name:        what a user types, e.g. ``"rnd"`` in ``--novelty rnd``; unique per kind.
    config:      a :class:`ComponentConfig` subclass; its defaults are the component's defaults.
    factory:     ``factory(config) -> object`` implementing the protocol of the kind
                 (:mod:`scaleframe.interfaces`). For ``method`` components the factory is not
                 called by the core: the method's config (a :class:`MethodConfig`) is the composition.
    description: one line for ``scaleframe plugins``.
    """

    kind: Kind
    name: str
    config: type[ComponentConfig]
    factory: Callable[[Any], Any]
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in kind_names():
            raise ValueError(f"component kind {self.kind!r} is not one of {', '.join(kind_names())} "
                             "(a plugin declares a new kind with scaleframe.kinds.declare_kind)")
        if not self.name or not all(c.isalnum() or c in "-_" for c in self.name):
            raise ValueError(f"component name {self.name!r} must be letters, digits, '-' or '_'")
        if not (isinstance(self.config, type) and issubclass(self.config, BaseModel)):
            raise ValueError(f"component {self.kind} {self.name!r}: config must be a pydantic model")
        if self.kind == "method" and not issubclass(self.config, MethodConfig):
            raise ValueError(f"method {self.name!r}: config must subclass MethodConfig")



@runtime_checkable
class CheckedWorldFactory(Protocol):
    """A world component's factory that can say in a moment, before the world is built, that it
    cannot be (a missing GL library): every command that builds a world calls it first."""

    def preflight(self, config: Any) -> None:
        """Raise a :class:`scaleframe.errors.ScaleframeError` in one line, or return."""
        ...


def preflight_world(factory: Any, config: Any) -> None:
    """``factory.preflight(config)`` where the world's factory declares it (:class:`CheckedWorldFactory`)."""
    if isinstance(factory, CheckedWorldFactory):
        factory.preflight(config)


@runtime_checkable
class DrawnWorldFactory(Protocol):
    """A world component's factory that draws the world's layout from above without building it
    (``scaleframe world``). Optional."""

    def top_down(self, config: Any, px_per_m: float | None = None) -> Any:
        """``uint8 [H, W, 3]`` BGR picture of the layout; a factory may also take ``trials``
        (label, start, goal) to mark."""
        ...


@runtime_checkable
class TrajectoryDrawingWorldFactory(Protocol):
    """A world component's factory that draws trajectories on the layout from above (the
    evaluation report's pictures). Optional."""

    def top_down_trajectories(self, config: Any, trajectories: Any, colors: Any, px_per_m: float | None = None) -> Any:
        """The top-down picture (BGR) with each trajectory (poses x, y[, yaw]) drawn in its BGR colour."""
        ...


@runtime_checkable
class PathSamplingWorldFactory(Protocol):
    """A world component's factory that says where the world's paths are without building it
    (the dataset's path coverage). Optional."""

    def path_samples(self, config: Any, spacing_m: float = 1.0) -> Any:
        """``float64 [N, 4]`` (x, y, dx, dy): points every ``spacing_m`` along the paths, with the
        unit direction of travel there, in m."""
        ...


@dataclass(frozen=True)
class ComponentInfo:
    """A registered component and who provides it (filled in by the plugin manager)."""

    component: Component
    plugin: str  # the plugin's registered name: its entry-point name for installed plugins
    module: str  # the module the plugin object lives in

    @property
    def kind(self) -> str:
        return self.component.kind

    @property
    def name(self) -> str:
        return self.component.name

    def build(self, config: BaseModel | None = None) -> Any:
        """Call the factory with ``config`` (the component's defaults when omitted); an exception
        from the factory is reported naming this component and its plugin."""
        from scaleframe.boundary import calling

        with calling(self, "its factory"):
            return self.component.factory(config if config is not None else self.component.config())
