"""Writing trajectories to the dataset: each trajectory whole or not at all.

A trajectory is first written as a group ``partial_NNNNN``; when all its arrays are in, it gets
``complete = True``, is renamed to ``traj_NNNNN`` and the file is flushed. Raw data goes to new
space at the end of the file and the metadata only changes at that flush, so a process killed
mid-trajectory leaves the file as it was after the previous trajectory (plus unreferenced bytes);
the next writer removes any leftover partial group.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from scaleframe.data.format import (
    FIELDS,
    FILE_ATTRS,
    FORMAT_VERSION,
    FRAME_CHUNK,
    GROUP_PREFIX,
    PARTIAL_PREFIX,
    DatasetError,
    group_name,
)


@dataclass
class Trajectory:
    """One trajectory's arrays (see :mod:`scaleframe.data.format`) and attributes."""

    index: int
    rgb: np.ndarray
    odom: np.ndarray
    action: np.ndarray
    collision: np.ndarray
    time: np.ndarray
    gt_pose: np.ndarray
    lighting: str
    seed: int
    attrs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.rgb)
        for name in FIELDS:
            value = np.asarray(getattr(self, name))
            if len(value) != n:
                raise ValueError(f"trajectory {self.index}: {name} has {len(value)} rows, rgb has {n}")
            setattr(self, name, value.astype(FIELDS[name][0], copy=False))
        if self.rgb.ndim != 4 or self.rgb.shape[-1] != 3:
            raise ValueError(f"trajectory {self.index}: rgb must be [T, H, W, 3], got {self.rgb.shape}")

    @property
    def length(self) -> int:
        return len(self.rgb)


class DatasetWriter:
    """Appends complete trajectories to a dataset file, creating it with ``attrs`` if new.

    ``attrs`` must hold the root attributes of :data:`scaleframe.data.format.FILE_ATTRS` (the
    format version is added). Reopening an existing file checks that its attributes match, so that
    a resumed collection cannot mix two scenarios or image sizes in one file.
    """

    def __init__(self, path: str | Path, attrs: dict[str, Any]) -> None:
        self.path = Path(path)
        attrs = {**attrs, "format_version": FORMAT_VERSION}
        missing = [a for a in FILE_ATTRS if a not in attrs]
        if missing:
            raise ValueError(f"dataset attributes missing: {', '.join(missing)}")
        if self.path.exists() and not h5py.is_hdf5(self.path):
            raise DatasetError(f"{self.path} exists and is not an HDF5 file; choose another --out")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.file = h5py.File(self.path, "a")
        except OSError as exc:
            raise DatasetError(f"{self.path} cannot be opened for writing ({exc}); if it is "
                               "truncated, move it away and collect again") from None
        if FILE_ATTRS[0] in self.file.attrs:
            self._check_same(attrs)
        else:
            for key, value in attrs.items():
                self.file.attrs[key] = value
        for name in [n for n in self.file if n.startswith(PARTIAL_PREFIX)]:
            del self.file[name]  # an interrupted trajectory from an earlier run
        self.file.flush()

    def _check_same(self, attrs: dict[str, Any]) -> None:
        for key in FILE_ATTRS:
            old = self.file.attrs.get(key)
            new = attrs[key]
            if old is None or not np.array_equal(np.asarray(old), np.asarray(new)):
                raise DatasetError(f"{self.path} was collected with {key} = {_show(old)}, not "
                                   f"{_show(new)}; use another --out or the same settings")

    def indices(self) -> set[int]:
        """Indices of the complete trajectories already in the file."""
        out = set()
        for name, group in self.file.items():
            if name.startswith(GROUP_PREFIX) and group.attrs.get("complete", False):
                out.add(int(name[len(GROUP_PREFIX):]))
        return out

    def lengths(self) -> dict[int, int]:
        """Frames of each complete trajectory already in the file, by index."""
        return {i: int(self.file[group_name(i)].attrs["length"]) for i in sorted(self.indices())}

    def write(self, traj: Trajectory) -> None:
        """Write one trajectory whole; a trajectory index already present is an error."""
        final = group_name(traj.index)
        if final in self.file:
            raise DatasetError(f"{self.path} already holds {final}")
        partial = PARTIAL_PREFIX + final[len(GROUP_PREFIX):]
        if partial in self.file:
            del self.file[partial]
        group = self.file.create_group(partial)
        for name in FIELDS:
            value = getattr(traj, name)
            if name == "rgb":
                chunks = (min(FRAME_CHUNK, max(1, len(value))), *value.shape[1:])
                group.create_dataset(name, data=value, chunks=chunks, compression="gzip",
                                     compression_opts=4, shuffle=True)
            else:
                group.create_dataset(name, data=value)
        # the file's attributes are repeated on the group, so a group copied elsewhere describes itself
        described = {key: self.file.attrs[key] for key in FILE_ATTRS}
        for key, value in {**described, **traj.attrs, "lighting": traj.lighting, "seed": traj.seed,
                           "index": traj.index, "length": traj.length}.items():
            group.attrs[key] = value
        group.attrs["complete"] = True
        self.file.move(partial, final)
        self.file.flush()
        os.fsync(self.file.id.get_vfd_handle())

    def set_attr(self, key: str, value: Any) -> None:
        self.file.attrs[key] = value
        self.file.flush()

    def close(self) -> None:
        if self.file.id.valid:
            self.file.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return str(value.tolist())
    if isinstance(value, bytes):
        return value.decode()
    return repr(value)
