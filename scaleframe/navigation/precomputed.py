"""What a navigator derives from a map and a bundle before its first step, kept for the next run.

Two things cost most of a run's start-up and depend only on the map's node images and the
bundle's weights: the place descriptors of every node (the goal's lookup and the place likelihood
search them) and the ground gate's sample of node images scored by the controller
(``navigation.lost_ground_quantile``). :class:`Precomputed` keeps each as one ``.npy`` file named
by a digest of exactly what it was computed from (the node images' bytes, the component's weights
and settings, scaleframe's version), so a changed map or bundle is never served an old result.
A kept result is checked before it is used: a few of its rows are computed again and must agree
(a change in how descriptors are computed is caught too); one that does not is computed again and
replaced.

Results are read from the map's own folder first (``<map>.precomputed/``, where the shipped map's
lie) and then from the user's cache folder (``$SCALEFRAME_CACHE_DIR``, else
``$XDG_CACHE_HOME/scaleframe``, else ``~/.cache/scaleframe``), where new ones are written (whole:
under a temporary name, then renamed). A cache folder that cannot be written only costs the
next run the same start-up again.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from pydantic import BaseModel

#: how many of a kept result's rows are computed again before it is used
CHECK_ROWS = 6


def cache_folder() -> Path:
    """Where results not shipped beside their map are kept (and written)."""
    if os.environ.get("SCALEFRAME_CACHE_DIR"):
        return Path(os.environ["SCALEFRAME_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "scaleframe"


def beside(map_path: str | Path) -> Path:
    """The folder beside a map file where its shipped results lie: ``garden-map.h5`` ->
    ``garden-map.precomputed``."""
    path = Path(map_path)
    return path.with_name(path.stem + ".precomputed")


@runtime_checkable
class Weighted(Protocol):
    """A component with weights and buffers (every component protocol with weights declares it)."""

    def state_dict(self) -> dict[str, Any]: ...


@runtime_checkable
class Configured(Protocol):
    """A component that keeps its settings (its :class:`scaleframe.components.ComponentConfig`)."""

    config: Any


def digest_state(module: Any) -> str | None:
    """sha256 of a component's weights and buffers (its ``state_dict``) and its settings, or None
    when it has neither (then nothing it computes is kept)."""
    weighted = isinstance(module, Weighted)
    settings = module.config if isinstance(module, Configured) else None
    if not weighted and settings is None:
        return None
    h = hashlib.sha256()
    for key, value in sorted((module.state_dict() if weighted else {}).items()):
        h.update(key.encode())
        if isinstance(value, torch.Tensor):
            h.update(str((value.dtype, tuple(value.shape))).encode())
            h.update(value.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    if isinstance(settings, BaseModel):
        h.update(settings.model_dump_json().encode())
    return h.hexdigest()


class Precomputed:
    """Results kept on disk for one map: see the module's docstring.

    folders: where to look, in order; the last is where new results are written.
    say: hears one line per result (read, or computed and kept), with its time.
    """

    def __init__(self, folders: Sequence[Path], say: Callable[[str], None] | None = None) -> None:
        self.folders = [Path(f) for f in folders]
        self.say = say
        self._images: dict[int, str] = {}

    @classmethod
    def for_map(cls, map_path: str | Path, say: Callable[[str], None] | None = None) -> Precomputed:
        return cls([beside(map_path), cache_folder()], say)

    def images_digest(self, rgb: np.ndarray) -> str:
        """sha256 of the node images (made once per array)."""
        key = id(rgb)
        if key not in self._images:
            self._images[key] = hashlib.sha256(np.ascontiguousarray(rgb).data).hexdigest()
        return self._images[key]

    def array(self, what: str, name: str, key: dict[str, Any], compute: Callable[[], np.ndarray],
              rows: Callable[[np.ndarray], np.ndarray], check: np.ndarray) -> np.ndarray:
        """The result ``compute()`` would give for ``key``: a kept one whose rows ``check`` agree
        with ``rows(check)`` (computed now), else ``compute()``, then kept. ``what`` names it in
        the lines said."""
        from scaleframe import __version__

        began = time.process_time()
        digest = hashlib.sha256(json.dumps({"name": name, "version": __version__, **key},
                                           sort_keys=True).encode()).hexdigest()[:24]
        file = f"{name}-{digest}.npy"
        for folder in self.folders:
            kept = self._read(folder / file)
            if kept is not None and len(check) and len(kept) > int(check.max()) and \
                    np.allclose(kept[check], rows(check), rtol=1e-4, atol=1e-5):
                self._said(f"{what}: read from {folder} ({time.process_time() - began:.1f} s of CPU)")
                return kept
        value = np.asarray(compute())
        where = self._write(self.folders[-1] / file, value)
        self._said(f"{what}: computed in {time.process_time() - began:.1f} s of CPU"
                   + (f", kept in {where.parent} for the next run" if where else ""))
        return value

    def _said(self, line: str) -> None:
        if self.say is not None:
            self.say(line)

    @staticmethod
    def _read(path: Path) -> np.ndarray | None:
        try:
            return np.load(path, allow_pickle=False) if path.is_file() else None
        except (OSError, ValueError, EOFError):  # a torn or foreign file: computed again
            return None

    @staticmethod
    def _write(path: Path, value: np.ndarray) -> Path | None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                np.save(f, value, allow_pickle=False)
            tmp.replace(path)
        except OSError:  # a read-only or full cache folder: the next run computes it again
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # its folder could not be made either
                pass
            return None
        return path


def check_rows(count: int, n: int = CHECK_ROWS) -> np.ndarray:
    """The rows of a kept result of ``count`` rows computed again before it is used (spread
    evenly, first and last included)."""
    if count <= 0:
        return np.zeros(0, np.int64)
    return np.unique(np.linspace(0, count - 1, min(n, count)).round().astype(np.int64))
