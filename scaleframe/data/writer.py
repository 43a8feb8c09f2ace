"""Writing trajectories to a dataset folder: each trajectory whole or not at all.

A trajectory is written to ``.traj_NNNNN.h5.partial`` in the dataset folder, closed and fsynced,
then renamed to ``traj_NNNNN.h5`` and the folder fsynced; the root attributes (``attrs.json``) are
replaced the same way (see :mod:`scaleframe.data.format`). A rename is atomic, so a process killed
at any instant leaves every trajectory it finished readable and at most one ``.partial`` file,
which readers ignore and the next writer removes. One writer at a time: the folder is locked while
a writer has it open, and a second writer is refused.
"""

from __future__ import annotations

import fcntl
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from scaleframe.data.format import (
    ATTRS_FILE,
    FIELDS,
    FILE_ATTRS,
    FORMAT_VERSION,
    FRAME_CHUNK,
    TRAJ_FILE,
    DatasetError,
    group_name,
    is_temporary,
    plain,
    temp_name,
    traj_file_name,
)
from scaleframe.data.reader import one_line, open_trajectory_file, read_attrs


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
    """Adds complete trajectories to a dataset folder, creating it with ``attrs`` if new.

    ``attrs`` must hold the root attributes of :data:`scaleframe.data.format.FILE_ATTRS` (the
    format version is added). Reopening an existing dataset checks that its attributes match, so
    that a resumed collection cannot mix two scenarios or image sizes in one dataset. A path that
    is a file (a single-file dataset of format 1 included), lies under a file, or is a folder of
    something else is refused before anything is written.
    """

    def __init__(self, path: str | Path, attrs: dict[str, Any]) -> None:
        self.path = Path(path)
        attrs = {**attrs, "format_version": FORMAT_VERSION}
        missing = [a for a in FILE_ATTRS if a not in attrs]
        if missing:
            raise ValueError(f"dataset attributes missing: {', '.join(missing)}")
        check_dataset_path(self.path)
        created = [p for p in (self.path, *self.path.parents) if not p.exists()]
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            # held open for the folder's fsyncs, and locked for as long as this writer lives
            self._folder: int | None = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as exc:
            raise DatasetError(f"{self.path} cannot be created ({one_line(exc)}); choose another --out"
                               ) from None
        try:
            try:
                fcntl.flock(self._folder, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise DatasetError(f"{self.path} is open in another writer (a `scaleframe collect` "
                                   "still running?); wait until it ends, or choose another --out") from None
            except OSError:
                pass  # a file system without locks: one writer at a time is then the user's to keep
            for folder in created:
                _fsync(folder.parent)
            self._start(attrs)
        except BaseException:
            self.close()
            raise

    def _start(self, attrs: dict[str, Any]) -> None:
        if (self.path / ATTRS_FILE).exists():
            self.attrs = read_attrs(self.path)
            self._check_same(attrs)
            new = False
        else:
            others = sorted(n for n in os.listdir(self.path) if not is_temporary(n))
            if others:
                raise DatasetError(f"{self.path} is a folder but not a scaleframe dataset (no {ATTRS_FILE}, "
                                   f"and it holds {others[0]}); choose another --out")
            self.attrs = {key: plain(value) for key, value in attrs.items()}
            new = True
        for name in os.listdir(self.path):
            if is_temporary(name):  # cut short by an earlier writer's end
                (self.path / name).unlink()
        if new:
            self._write_attrs()
        else:
            _fsync(self.path)

    def _check_same(self, attrs: dict[str, Any]) -> None:
        for key in FILE_ATTRS:
            old = self.attrs.get(key)
            new = attrs[key]
            if old is None or not np.array_equal(np.asarray(old), np.asarray(new)):
                raise DatasetError(f"{self.path} was collected with {key} = {_show(old)}, not "
                                   f"{_show(new)}; use another --out or the same settings")

    def indices(self) -> set[int]:
        """Indices of the complete trajectories already in the dataset."""
        return {int(m.group(1)) for m in map(TRAJ_FILE.match, os.listdir(self.path)) if m}

    def lengths(self) -> dict[int, int]:
        """Frames of each complete trajectory already in the dataset, by index."""
        return {i: int(attrs["length"]) for i, attrs in self.trajectory_attrs().items()}

    def trajectory_attrs(self) -> dict[int, dict[str, Any]]:
        """The attributes of each complete trajectory already in the dataset, by index."""
        out = {}
        for i in sorted(self.indices()):
            where = self.path / traj_file_name(i)
            with open_trajectory_file(where, self.path) as f:
                out[i] = {key: plain(value) for key, value in f.attrs.items()}
        return out

    def write(self, traj: Trajectory) -> None:
        """Write one trajectory whole; a trajectory index already present is an error."""
        if self._folder is None:
            raise ValueError(f"the writer of {self.path} is closed")
        final = self.path / traj_file_name(traj.index)
        if final.exists():
            raise DatasetError(f"{self.path} already holds {group_name(traj.index)}")
        partial = self.path / temp_name(final.name)
        with h5py.File(partial, "w") as f:
            for name in FIELDS:
                value = getattr(traj, name)
                if name == "rgb":
                    chunks = (min(FRAME_CHUNK, max(1, len(value))), *value.shape[1:])
                    f.create_dataset(name, data=value, chunks=chunks, compression="gzip",
                                     compression_opts=4, shuffle=True)
                else:
                    f.create_dataset(name, data=value)
            # the root attributes are repeated in each file, so a file copied elsewhere describes itself
            described = {key: self.attrs[key] for key in FILE_ATTRS}
            for key, value in {**described, **traj.attrs, "lighting": traj.lighting, "seed": traj.seed,
                               "index": traj.index, "length": traj.length, "complete": True}.items():
                f.attrs[key] = value
        _fsync(partial)
        os.rename(partial, final)
        _fsync(self.path)

    def set_attr(self, key: str, value: Any) -> None:
        """Set one root attribute; ``attrs.json`` is replaced whole."""
        self.attrs[key] = plain(value)
        self._write_attrs()

    def _write_attrs(self) -> None:
        write_atomic(self.path / ATTRS_FILE, (json.dumps(self.attrs, indent=2) + "\n").encode())

    def close(self) -> None:
        """Release the folder (and its lock); writing after this is an error."""
        fd, self._folder = getattr(self, "_folder", None), None
        if fd is not None:
            os.close(fd)

    def __del__(self) -> None:  # a writer dropped unclosed releases its folder
        self.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` with ``data`` so that a kill at any instant leaves the old or the new file."""
    partial = path.with_name(temp_name(path.name))
    with open(partial, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(partial, path)
    _fsync(path.parent)


def _fsync(path: Path) -> None:
    """Flush a file, or a folder (a rename or a new name reaches the disk with the folder's fsync)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def check_dataset_path(path: Path) -> None:
    """Refuse, before writing anything, a dataset path that cannot become a dataset folder."""
    if path.exists() and not path.is_dir():
        if h5py.is_hdf5(path):
            stem = path.name[:-3] if path.name.endswith(".h5") else path.name + "-folder"
            target = path.with_name(stem)
            raise DatasetError(f"{path} is a single-file dataset (format 1), which is read but no longer "
                               f"written; run `scaleframe data convert {path} {target}` and use {target}")
        raise DatasetError(f"{path} exists and is a file, not a dataset folder; choose another --out")
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise DatasetError(f"{path} cannot be created: {parent} is a file, not a folder; "
                                   "choose another --out")
            return


def _show(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return str(value.tolist())
    if isinstance(value, np.generic):  # 0, not np.int64(0)
        value = value.item()
    if isinstance(value, bytes):
        return value.decode()
    return repr(value)
