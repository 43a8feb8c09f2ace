"""Maps the repository's folders onto installed package names (metadata is in pyproject.toml)."""

from setuptools import find_packages, setup

# folder in the repository -> top-level package name once installed
FOLDERS = {"scaleframe": "scaleframe", "plugins": "scaleframe_plugins", "worlds": "scaleframe_worlds"}


def _packages() -> list[str]:
    names = []
    for folder, package in FOLDERS.items():
        names.append(package)
        names += [f"{package}.{sub}" for sub in find_packages(folder)]
    return names


setup(packages=_packages(), package_dir={package: folder for folder, package in FOLDERS.items()})
