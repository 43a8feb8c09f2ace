"""Settings an experiment retired: a config or bundle written before still loads.

A model derives from :class:`RetiringSettings` and lists its retired fields in a ``retired_fields``
class variable, ``{name: (old default, what replaced it)}``, with ``retired_section`` the name its
messages use. The config loader lets a retired key through to the model's validator, which reads
it as its old default (and drops it) or refuses any other value in one line naming what replaced it.
"""

from __future__ import annotations

from typing import Any, ClassVar, Protocol, runtime_checkable

from pydantic import BaseModel, model_validator


@runtime_checkable
class RetiresFields(Protocol):
    """A settings model that lists its retired fields (module doc)."""

    retired_fields: ClassVar[dict[str, tuple[Any, str]]]


def retired_fields(model: type) -> dict[str, tuple[Any, str]]:
    """``model``'s retired fields, ``{name: (old default, what replaced it)}``; none where it lists none."""
    return model.retired_fields if isinstance(model, RetiresFields) else {}


def _is_off(value: Any) -> bool:
    return value is None or (isinstance(value, str) and value.strip().lower() in ("off", "none"))


def drop_retired(data: Any, section: str, retired: dict[str, tuple[Any, str]]) -> Any:
    """``data`` without the retired keys that hold their old default; a retired key with another
    value is refused in one line naming what replaced it."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for key, (default, replaced) in retired.items():
        if key in out:
            value = out.pop(key)
            if value != default and not (default is None and _is_off(value)):
                raise ValueError(f"{section}.{key} is no longer a setting: {replaced}; remove it")
    return out


class RetiringSettings(BaseModel):
    """Base of a settings model with retired fields: its input goes through :func:`drop_retired`
    (``retired_section``: the section's name in the messages, e.g. ``navigation``)."""

    retired_fields: ClassVar[dict[str, tuple[Any, str]]] = {}
    retired_section: ClassVar[str] = ""

    @model_validator(mode="before")
    @classmethod
    def _drop_retired(cls, data: Any) -> Any:
        return drop_retired(data, cls.retired_section, cls.retired_fields) if cls.retired_fields else data
