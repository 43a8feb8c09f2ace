"""Helpers that make real installed-looking distributions on a temporary sys.path entry."""

from __future__ import annotations

import importlib
import sys
import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KNN_EXAMPLE = REPO / "examples" / "knn-novelty"


def make_distribution(site: Path, dist: str, entry_points: dict[str, str],
                      modules: dict[str, str] | None = None) -> None:
    """Write ``<dist>-0.1.dist-info`` with ``entry_points.txt`` (group scaleframe) and modules."""
    info = site / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    lines = "\n".join(f"{name} = {target}" for name, target in entry_points.items())
    (info / "entry_points.txt").write_text(f"[scaleframe]\n{lines}\n")
    for module, source in (modules or {}).items():
        (site / f"{module}.py").write_text(textwrap.dedent(source))


def activate(site: Path, *extra: Path) -> list[str]:
    """Put ``site`` (and extra folders) on sys.path; returns the entries to remove afterwards."""
    entries = [str(p) for p in (site, *extra)]
    for entry in entries:
        sys.path.insert(0, entry)
    importlib.invalidate_caches()
    return entries


def deactivate(entries: list[str], modules: tuple[str, ...] = ()) -> None:
    for entry in entries:
        sys.path.remove(entry)
    for module in modules:
        sys.modules.pop(module, None)
    importlib.invalidate_caches()


@contextmanager
def installed_plugin(tmp_path: Path, monkeypatch, dist: str, entry: str, module: str, source: str) -> Iterator[None]:
    """One distribution ``dist`` with entry point ``entry`` = ``module`` (its ``source``) installed
    on a temporary path for the ``with`` block, with the plugin environment variables unset."""
    from scaleframe.plugins import AUTOLOAD_ENV, EXPLICIT_ENV

    monkeypatch.delenv(AUTOLOAD_ENV, raising=False)
    monkeypatch.delenv(EXPLICIT_ENV, raising=False)
    site = tmp_path / "site"
    make_distribution(site, dist, {entry: module}, {module: source})
    entries = activate(site)
    try:
        yield
    finally:
        deactivate(entries, (module,))
