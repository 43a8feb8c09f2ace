"""The packages' import graph has no cycle, counting every import a module makes.

The graph is built from the source with ``ast``, not by importing: every ``import`` and
``from ... import`` anywhere in a module counts, inside functions (lazy imports) and under
``if TYPE_CHECKING:`` included. Its nodes are modules: ``from pkg import name`` where ``pkg.name``
is a module is an edge to that module, otherwise an edge to ``pkg`` itself (its ``__init__``).
Importing ``a.b.c`` also runs ``a/__init__`` and ``a/b/__init__``; those implicit edges are left
out, as each package's ``__init__`` is checked through its own imports.
"""

from __future__ import annotations

import ast
import tomllib
from collections import deque
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def project_modules() -> dict[str, Path]:
    """Every module of the installed packages (scaleframe, scaleframe_plugins, scaleframe_worlds)."""
    folder_of = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    modules: dict[str, Path] = {}
    for package, folder in folder_of.items():
        root = REPO / folder
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join([package, *parts])] = path
    return modules


def module_imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules that module ``name`` (source at ``path``) imports anywhere in it."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    edges: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            edges.update(alias.name for alias in node.names if alias.name in modules)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join(parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                if submodule in modules:
                    edges.add(submodule)
                elif base in modules:
                    edges.add(base)
    edges.discard(name)
    return edges


def import_graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: module_imports(name, path, modules) for name, path in modules.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return components


def shortest_cycle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """A shortest cycle through the component's first module, as a list that ends where it starts."""
    members = set(component)
    start = component[0]
    came_from: dict[str, str] = {}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        for child in sorted(graph[node] & members):
            if child == start:
                path = [node]
                while path[-1] != start:
                    path.append(came_from[path[-1]])
                return [*reversed(path), start]
            if child not in came_from:
                came_from[child] = node
                queue.append(child)
    raise AssertionError(f"no cycle through {start}")


def test_the_graph_sees_lazy_type_checking_and_submodule_imports():
    graph = import_graph()
    assert len(graph) > 100
    # `from scaleframe.commands import collect_cmd` is an edge to the submodule
    assert "scaleframe.commands.collect_cmd" in graph["scaleframe.commands"]
    # scaleframe/__init__.py imports the bundle inside a function
    assert "scaleframe.bundle" in graph["scaleframe"]


def test_relative_and_aliased_imports_resolve(tmp_path):
    modules = {"pkg": tmp_path / "pkg/__init__.py", "pkg.a": tmp_path / "pkg/a.py", "pkg.b": tmp_path / "pkg/b.py"}
    (tmp_path / "pkg").mkdir()
    modules["pkg"].write_text("from . import a\n")
    modules["pkg.b"].write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import thing\n")
    modules["pkg.a"].write_text("def f():\n    import pkg.b as b\n    from pkg import VALUE\n")
    assert module_imports("pkg", modules["pkg"], modules) == {"pkg.a"}
    assert module_imports("pkg.b", modules["pkg.b"], modules) == {"pkg.a"}
    assert module_imports("pkg.a", modules["pkg.a"], modules) == {"pkg", "pkg.b"}
    graph = {name: module_imports(name, path, modules) for name, path in modules.items()}
    assert strongly_connected(graph) == [["pkg", "pkg.a", "pkg.b"]]
    assert shortest_cycle(graph, ["pkg.a", "pkg.b"]) == ["pkg.a", "pkg.b", "pkg.a"]


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    cycles = [" -> ".join(shortest_cycle(graph, component)) for component in strongly_connected(graph)]
    assert not cycles, "import cycles (each a shortest cycle of a strongly connected group):\n" + "\n".join(
        f"  {cycle}  [group: {', '.join(component)}]"
        for cycle, component in zip(cycles, strongly_connected(graph), strict=True)
    )
