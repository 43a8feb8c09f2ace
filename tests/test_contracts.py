"""No contract in scaleframe/ is found by ``getattr`` or ``hasattr``.

What the core calls on a component or a config is declared: in a protocol of
:mod:`scaleframe.interfaces` (``DeployedModel.place``, ``Navigator.notes``), or, where a member is
optional, in a small ``runtime_checkable`` protocol checked with ``isinstance`` (``ModelsGround``,
``CheckedWorldFactory``, ``RuntimeSettings``, ...). This test reads every module of scaleframe/
with ``ast`` and fails on a ``getattr``/``hasattr`` call that is not in :data:`ALLOWED`, each of
whose entries says why it reads no contract. An entry whose call is gone fails too, so that the
list stays short.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "scaleframe"

#: (module path under scaleframe/, the attribute argument's source) -> why it is no contract
ALLOWED: dict[tuple[str, str], str] = {
    # argparse namespaces: the attributes are the parser's own destinations
    ("cli.py", "a.dest"): "argparse: the chosen subcommand's destination on the parsed namespace",
    ("commands/collect_cmd.py", "flag"): "argparse: a fixed list of the command's own flags",
    ("commands/map_cmd.py", "k"): "argparse: a fixed list of the command's own flags",
    ("commands/options.py", "f'select_{k}'"): "argparse: the --<kind> shorthand flags the parser adds",
    ("commands/train_cmd.py", "f'select_{k}'"): "argparse: the --<kind> shorthand flags the parser adds",
    # pydantic models and dataclasses read by their own declared field names
    ("config.py", "'model_fields'"): "pydantic: walking a field's annotation, which may be no model at all",
    ("deployment.py", "f"): "the fields the settings class declares in runtime_fields, copied by name",
    ("data/writer.py", "name"): "a Trajectory dataclass's own FIELDS, looped over",
    ("data/writer.py", "'_folder'"): "the writer's own lock, unset when __init__ failed before taking it",
    # Python, torch, numpy and plugin-loading internals
    ("kinds.py", "'_is_protocol'"): "typing: which bases of a protocol are protocols (missing_members)",
    ("kinds.py", "name"): "missing_members: the members a protocol declares, checked on an object",
    ("data/__init__.py", "name"): "the module's lazy __getattr__: a name of the relabel module",
    ("kinds.py", "cls"): "importlib: a declared kind's protocol class, by the 'module:Class' it names",
    ("plugins.py", "'dist'"): "importlib.metadata: an entry point's distribution, absent on older Pythons",
    ("plugins.py", "'__name__'"): "a plugin object's module name for `scaleframe plugins` (a module or an object)",
    ("deployment.py", "'eval'"): "torch: a controller that is an nn.Module is put in eval mode",
    ("world_record.py", "'item'"): "numpy: an h5py attribute read back as a numpy scalar",
    # the MuJoCo world's internals, drawn by the visualizer where the world has them
    ("viz/replay.py", "'_move_mocaps'"): "MuJoCo world internals: its moving bodies set to a replayed time",
    ("viz/replay.py", "'model'"): "MuJoCo world internals: the compiled model, drawn where there is one",
    ("viz/replay.py", "'data'"): "MuJoCo world internals: the simulation state, drawn where there is one",
    ("viz/visualizer.py", "'model'"): "MuJoCo world internals: the compiled model, drawn where there is one",
    ("viz/visualizer.py", "'data'"): "MuJoCo world internals: the simulation state, drawn where there is one",
    ("viz/visualizer.py", "'ngeom'"): "MuJoCo: a world's `model` that is a MuJoCo model",
}


def attribute_lookups() -> dict[tuple[str, str], list[int]]:
    """Every ``getattr(obj, name, ...)`` and ``hasattr(obj, name)`` call in scaleframe/: (module,
    the source of ``name``) -> the lines it is on."""
    found: dict[tuple[str, str], list[int]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        module = path.relative_to(PACKAGE).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                    and node.func.id in ("getattr", "hasattr")):
                continue
            name = ast.unparse(node.args[1]) if len(node.args) > 1 else "?"
            found.setdefault((module, name), []).append(node.lineno)
    return found


def test_no_contract_is_found_by_getattr_or_hasattr() -> None:
    found = attribute_lookups()
    unexplained = [f"scaleframe/{module}:{lines[0]}: {name}" for (module, name), lines in found.items()
                   if (module, name) not in ALLOWED]
    assert not unexplained, ("getattr/hasattr on a component or a config reads a contract; declare the member "
                             "in a protocol (scaleframe.interfaces) instead, or allow it here with why it is "
                             "none:\n" + "\n".join(unexplained))


def test_every_allowed_lookup_is_still_there() -> None:
    gone = sorted(f"{module}: {name}" for module, name in ALLOWED if (module, name) not in attribute_lookups())
    assert not gone, "allowed lookups no longer in the code; remove them from ALLOWED:\n" + "\n".join(gone)


def test_the_optional_members_are_declared_protocols() -> None:
    """The members once found by getattr, now checked by isinstance against declared protocols."""
    import numpy as np

    from scaleframe.components import RuntimeSettings, runtime_fields
    from scaleframe.interfaces import DeployedModel, ModelsGround, TakesPoseSource
    from scaleframe.retired import retired_fields

    class Ground:
        def ground_novelty(self, rgb: np.ndarray) -> float:
            return 0.0

    assert isinstance(Ground(), ModelsGround) and issubclass(Ground, ModelsGround)
    assert not isinstance(Ground(), TakesPoseSource)
    assert not isinstance(object(), RuntimeSettings) and runtime_fields(object) == ()
    assert retired_fields(object) == {}
    assert {"place", "describe"} <= set(DeployedModel.__annotations__) | set(vars(DeployedModel))
