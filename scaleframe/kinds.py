"""The kinds of component, each declared once.

A kind is a slot a configuration fills with one component by name (``--novelty rnd``). Its
:class:`ComponentKind` is everything the core needs to know of it:

- the protocol its components implement (:mod:`scaleframe.interfaces`, or a plugin's own module),
  checked when a component is built;
- the component picked when neither the user nor the method names one;
- the training stages whose results are its weights (the bundle's ``KIND.safetensors``) and the
  stages its component may train itself (:class:`scaleframe.interfaces.TrainsItself`);
- whether a bundle may lack its weights (one trained before the kind existed).

The configuration's sections, the command line's ``--KIND`` flags, the bundle's weight files, the
training driver's stages and the evaluation's training key are all read from here. A plugin adds a
kind with :func:`declare_kind` when its module is imported (before its components are collected),
plus the protocol its components implement; a stage number no built-in kind writes is a new
stage, run after the others, which the kind's component must train itself.

The order of declaration is the order in which kinds are resolved and written: the method first,
since it picks the others, then the world, whose data the rest are trained on.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True)
class ComponentKind:
    """One kind of component.

    name:      the section and flag name, e.g. ``"novelty"`` (``[novelty]``, ``--novelty NAME``).
    protocol:  ``"module:Class"`` of the protocol its components implement (imported when a
               component is built, so that declaring a kind imports nothing); None: none checked.
    default:   the component used when neither the user nor the method names one (if installed).
    writes:    the training stages whose results are its weights; none: it keeps no weights.
    owns:      the stages its component may train itself, in ``writes``; where several kinds own
               one stage, the kind whose first owned stage it is is asked first.
    optional:  a bundle may lack its weights (it was trained before the kind's stage existed).
    shorthand: the command line has ``--NAME`` for ``--set NAME.name=...``.
    """

    name: str
    protocol: str | None = None
    default: str | None = None
    writes: tuple[int, ...] = ()
    owns: tuple[int, ...] = ()
    optional: bool = False
    shorthand: bool = True
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name in ("name", "preset"):
            raise ValueError(f"component kind {self.name!r}: a kind's name must be an identifier other "
                             "than 'name' and 'preset'")
        if any(not isinstance(s, int) or s < 1 for s in self.writes):
            raise ValueError(f"component kind {self.name!r}: stages are whole numbers from 1, got {self.writes}")
        if not set(self.owns) <= set(self.writes):
            raise ValueError(f"component kind {self.name!r}: it owns stages {self.owns} but writes only "
                             f"{self.writes}; a stage a kind trains writes its weights")
        if self.protocol is not None and ":" not in self.protocol:
            raise ValueError(f"component kind {self.name!r}: protocol {self.protocol!r} must be 'module:Class'")

    @property
    def weights_file(self) -> str | None:
        """The bundle's file of its weights, or None for a kind that keeps none."""
        return f"{self.name}.safetensors" if self.writes else None

    def protocol_class(self) -> type | None:
        """The protocol, imported."""
        if self.protocol is None:
            return None
        module, _, cls = self.protocol.partition(":")
        return getattr(importlib.import_module(module), cls)

    def missing(self, component: Any) -> list[str]:
        """The members of the kind's protocol that ``component`` lacks (none without a protocol)."""
        protocol = self.protocol_class()
        return [] if protocol is None else missing_members(component, protocol)


def missing_members(obj: object, protocol: type) -> list[str]:
    """The attributes and methods of ``protocol`` (and the protocols it extends) that ``obj`` lacks."""
    names: list[str] = []
    for base in protocol.__mro__:
        if base is Protocol or not getattr(base, "_is_protocol", False):
            continue
        for name in (*base.__dict__.get("__annotations__", {}), *base.__dict__):
            if not name.startswith("_") and name not in names:
                names.append(name)
    return [name for name in names if not hasattr(obj, name)]


_INTERFACES = "scaleframe.interfaces"
_DECLARED: dict[str, ComponentKind] = {}


def declare_kind(kind: ComponentKind) -> ComponentKind:
    """Add ``kind``; a name declared before is refused (ValueError)."""
    if kind.name in _DECLARED:
        raise ValueError(f"component kind {kind.name!r} is declared twice")
    _DECLARED[kind.name] = kind
    return kind


def withdraw_kind(name: str) -> None:
    """Take a kind out again (the counterpart of :func:`declare_kind`, for a plugin unloaded)."""
    _DECLARED.pop(name, None)


@contextmanager
def declared(kind: ComponentKind) -> Iterator[ComponentKind]:
    """``kind`` declared for the duration of a ``with`` block."""
    declare_kind(kind)
    try:
        yield kind
    finally:
        withdraw_kind(kind.name)


for _kind in (
    ComponentKind("method", default="scale",
                  description="a composition: which component of each kind, and its own settings"),
    ComponentKind("world", f"{_INTERFACES}:World", "garden", description="the simulated or real robot"),
    ComponentKind("encoder", f"{_INTERFACES}:Encoder", "vqvae", writes=(1, 2), owns=(1, 2),
                  description="frames to latents (stage 1; fine-tuned in stage 2)"),
    ComponentKind("value", f"{_INTERFACES}:ValueFunction", "iql", writes=(2,), owns=(2,),
                  description="the goal-conditioned value function and policy (stage 2)"),
    ComponentKind("affordance", f"{_INTERFACES}:AffordanceModel", "cvae-gru", writes=(2,),
                  description="imagined latent trajectories (stage 2)"),
    ComponentKind("novelty", f"{_INTERFACES}:NoveltyEstimator", "rnd", writes=(3,), owns=(3,),
                  description="how unfamiliar a latent is (stage 3)"),
    ComponentKind("planner", f"{_INTERFACES}:Planner", "mppi", description="recovery's search over imagined plans"),
    # a method that names no controller drives with its value function's own policy
    ComponentKind("controller", f"{_INTERFACES}:Controller", "policy", writes=(4,), owns=(4,), optional=True,
                  description="the local controller toward the next route nodes (stage 4)"),
    # a method that names no place recognizer gets the one without weights (it trains nothing)
    ComponentKind("place", f"{_INTERFACES}:PlaceRecognizer", "colour", writes=(5,), owns=(5,), optional=True,
                  description="place recognition on the map (stage 5)"),
):
    declare_kind(_kind)


def kinds() -> tuple[ComponentKind, ...]:
    """Every declared kind, in the order they are resolved."""
    return tuple(_DECLARED.values())


def kind_names() -> tuple[str, ...]:
    """The declared kinds' names, in the order they are resolved."""
    return tuple(_DECLARED)


def get_kind(name: str) -> ComponentKind | None:
    """The kind called ``name``, or None."""
    return _DECLARED.get(name)


def weighted_kinds() -> dict[str, str]:
    """``{kind: weights file}`` of every kind that keeps weights in a bundle."""
    return {k.name: k.weights_file for k in _DECLARED.values() if k.weights_file is not None}


def optional_kinds() -> tuple[str, ...]:
    """The kinds whose weights a bundle may lack."""
    return tuple(k.name for k in _DECLARED.values() if k.writes and k.optional)


def stages() -> tuple[int, ...]:
    """Every training stage, in the order they run."""
    return tuple(sorted({s for k in _DECLARED.values() for s in k.writes}))


def stage_outputs(stage: int) -> tuple[str, ...]:
    """The kinds whose weights ``stage`` writes."""
    return tuple(k.name for k in _DECLARED.values() if stage in k.writes)


def stage_owners(stage: int) -> tuple[str, ...]:
    """The kinds whose component may train ``stage`` itself, in the order they are asked."""
    owners = [k for k in _DECLARED.values() if stage in k.owns]
    return tuple(k.name for k in sorted(owners, key=lambda k: k.owns.index(stage)))


def shorthand_kinds() -> tuple[str, ...]:
    """The kinds with a ``--KIND NAME`` flag."""
    return tuple(k.name for k in _DECLARED.values() if k.shorthand)
