"""How many configuration fields the project declares: each pydantic config model's own fields.

    python benchmarks/config_fields.py [--json OUT]

The models are found from what a user configures: the core's settings (``CoreConfig`` and its
sections) and the config of every component that scaleframe's own plugins register (third-party
plugins are not loaded), then every project model these reach, as a base class or as the type of a
field (e.g. ``world.behaviour``). Then the project's other pydantic models, loaded by then or in
:data:`CORE_MODULES`: every ``ComponentConfig`` subclass, and models such as ``RelabelConfig``
that stage 2 fills from the components' settings; the ``file`` column says whether a config file
sets the model's fields (``yes``) or the code does (``no``). A
model's own fields are those that no base class of it has: a subclass that only changes the
default of an inherited field (a method setting ``components``) adds nothing. A field whose type is
a section (``CoreConfig.navigation``) counts once in its model, and the section's fields in the
section's.

Prints one line per model, fewest fields first, then the total; ``--json OUT`` writes the same.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import typing
from pathlib import Path

from pydantic import BaseModel

from scaleframe.config import CoreConfig
from scaleframe.plugins import load_plugins

PROJECT_PACKAGES = ("scaleframe", "scaleframe_plugins", "scaleframe_worlds")
#: core modules that define pydantic models no config file reaches
CORE_MODULES = ("scaleframe.data.relabel",)


def _is_project_model(cls: object) -> bool:
    return (isinstance(cls, type) and issubclass(cls, BaseModel) and cls is not BaseModel
            and cls.__module__.split(".")[0] in PROJECT_PACKAGES)


def _all_subclasses(cls: type) -> list[type]:
    found: list[type] = []
    for sub in cls.__subclasses__():
        found += [sub, *_all_subclasses(sub)]
    return found


def _models_in(annotation: object) -> list[type[BaseModel]]:
    """The project models an annotation names, inside ``X | None``, ``list[X]``, ``dict[str, X]``, ..."""
    if _is_project_model(annotation):
        return [annotation]  # type: ignore[list-item]
    return [model for arg in typing.get_args(annotation) for model in _models_in(arg)]


def _reached(roots: list[type]) -> dict[str, type[BaseModel]]:
    """The project models among ``roots`` and those they reach as base classes or field types."""
    seen: dict[str, type[BaseModel]] = {}
    todo = list(roots)
    while todo:
        model = todo.pop()
        if not _is_project_model(model):
            continue
        key = f"{model.__module__}.{model.__qualname__}"
        if key in seen:
            continue
        seen[key] = model
        todo += model.__mro__[1:]
        for field in model.model_fields.values():
            todo += _models_in(field.annotation)
    return seen


def config_models() -> dict[type[BaseModel], bool]:
    """Every config model of the core and of scaleframe's own plugins (see the module doc), each
    with whether a config file sets its fields."""
    manager = load_plugins(autoload=False)
    in_file = _reached([CoreConfig, *(info.component.config for info in manager.components())])
    for module in CORE_MODULES:
        importlib.import_module(module)
    others = _reached([cls for cls in _all_subclasses(BaseModel) if _is_project_model(cls)])
    models = {model: True for model in in_file.values()}
    models.update({model: False for key, model in others.items() if key not in in_file})
    return models


def own_fields(model: type[BaseModel]) -> list[str]:
    """The fields ``model`` declares that none of its base classes has."""
    inherited = {name for base in model.__mro__[1:] if _is_project_model(base) for name in base.model_fields}
    return [name for name in model.model_fields if name not in inherited]


def count(models: dict[type[BaseModel], bool]) -> list[dict[str, typing.Any]]:
    """One row per model, fewest fields first (ties by name): name, module, own fields, whether a
    config file sets them."""
    rows = [{"model": model.__qualname__, "module": model.__module__, "fields": len(own_fields(model)),
             "file": in_file, "names": own_fields(model)} for model, in_file in models.items()]
    return sorted(rows, key=lambda row: (row["fields"], row["model"], row["module"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the counts to OUT")
    args = parser.parse_args(argv)
    rows = count(config_models())
    total = sum(row["fields"] for row in rows)
    width = max(len(row["model"]) for row in rows)
    for row in rows:
        print(f"{row['model']:<{width}}  {row['fields']:>3}  {'yes' if row['file'] else 'no ':<4}  {row['module']}")
    print(f"{'total':<{width}}  {total:>3}  in {len(rows)} models"
          f" ({sum(row['fields'] for row in rows if row['file'])} set in a config file)")
    if args.json is not None:
        args.json.write_text(json.dumps({"total": total, "models": len(rows), "per_model": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
