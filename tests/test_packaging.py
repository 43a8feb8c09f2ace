"""The install maps the repository's folders onto package names: every package is declared."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_folder_with_an_init_is_an_installed_package_under_its_mapped_name():
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    folder_of = setuptools["package-dir"]
    found = set()
    for package, folder in folder_of.items():
        for init in (REPO / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / folder)
            found.add(".".join([package, *rel.parts]))
    assert found == set(setuptools["packages"]), sorted(found ^ set(setuptools["packages"]))
