"""Reading a dataset for training and tools: every complete trajectory, validated, in memory.

Both layouts of :mod:`scaleframe.data.format` are read: a dataset folder (format 2) and a
single-file dataset (format 1). In a folder the ``traj_NNNNN.h5`` files are the dataset, in index
order; hidden ``.partial`` files, trajectories a kill cut short, are ignored and listed as
``interrupted``.

Frames are addressed by a **global frame index** over all trajectories in index order, so that
frozen features can be computed once per frame and looked up by index. Ground truth
(``gt_pose``) is never loaded here: ``load_gt_pose`` exists for diagnostics and plots only.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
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
    GROUP_PREFIX,
    PARTIAL_PREFIX,
    SINGLE_FILE_VERSION,
    TEMP_TRAJ_FILE,
    TRAJ_FILE,
    TRAJ_SUFFIX,
    DatasetError,
    group_name,
    is_temporary,
    plain,
)
from scaleframe.errors import one_line, read_json_object


@dataclass(frozen=True)
class TrajectoryInfo:
    """Where one trajectory lies in the global frame index, and its attributes."""

    name: str
    start: int
    length: int
    lighting: str
    attrs: dict[str, Any] = field(default_factory=dict)

    @property
    def stop(self) -> int:
        return self.start + self.length


class OfflineDataset:
    """All complete trajectories of a dataset, concatenated along the global frame index.

    Arrays (length N = ``num_frames``): ``rgb`` uint8 [N, H, W, 3], ``actions`` float32 [N, 2],
    ``collisions`` bool [N], ``odom`` float32 [N, 3], ``traj_id`` int64 [N] (position in
    ``trajectories``), ``step`` int64 [N] (index within its trajectory).

    Per trajectory (length ``len(trajectories)``), where it lies in the continuous drive it is a
    chunk of (its attributes ``recording``, ``recording_chunk``, ``continues``; see
    :mod:`scaleframe.data.collect`):

    - ``traj_recording`` int64: the recording's number. A trajectory without one (a dataset
      written before recordings) is a recording of its own, numbered after all stored numbers.
    - ``traj_chunk`` int64: its 0-based order within the recording (0 without one).
    - ``traj_continues`` bool: its first frame is the frame one control step after the last frame
      of the chunk before it in its recording (same recording, ``traj_chunk`` one less), and that
      chunk is in this dataset: odometry and time run on from one to the other. False for a
      recording's first chunk, after a collision's back-off, and where the chunk before is not
      here (a subset, or a collection killed before writing it).
    """

    def __init__(self, rgb: np.ndarray, actions: np.ndarray, collisions: np.ndarray, odom: np.ndarray,
                 trajectories: list[TrajectoryInfo], attrs: dict[str, Any], path: Path | None = None,
                 times: np.ndarray | None = None, interrupted: list[str] | None = None,
                 recording_arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        self.rgb = rgb
        self.actions = actions.astype(np.float32, copy=False)
        self.collisions = collisions.astype(bool, copy=False)
        self.odom = odom.astype(np.float32, copy=False)
        self.times = times if times is not None else np.zeros(len(rgb))
        self.trajectories = trajectories
        self.attrs = attrs
        self.path = path
        #: trajectories a kill cut short mid-write: ignored, removed by the next writer
        self.interrupted = list(interrupted or [])
        lengths = [t.length for t in trajectories]
        self.traj_id = np.repeat(np.arange(len(trajectories), dtype=np.int64), lengths)
        self.step = np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]) if lengths else \
            np.zeros(0, dtype=np.int64)
        self.traj_start = np.array([t.start for t in trajectories], dtype=np.int64)
        self.traj_length = np.array(lengths, dtype=np.int64)
        # (recording, chunk, continues) per trajectory: given (a subset's), or from the trajectories' attributes
        recording, chunk, continues = recording_arrays if recording_arrays is not None else _recordings(trajectories)
        self.traj_recording = np.asarray(recording, dtype=np.int64)
        self.traj_chunk = np.asarray(chunk, dtype=np.int64)
        # a chunk continues only from the chunk before it, and only when that one is here too
        present = set(zip(self.traj_recording.tolist(), self.traj_chunk.tolist(), strict=True))
        self.traj_continues = np.array([bool(c) and k > 0 and (r, k - 1) in present for r, k, c in zip(
            self.traj_recording.tolist(), self.traj_chunk.tolist(), np.asarray(continues).tolist(), strict=True)],
            dtype=bool)

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def from_arrays(cls, rgb: np.ndarray, traj_lengths: list[int], actions: np.ndarray,
                    collisions: np.ndarray, odom: np.ndarray, lighting: list[str],
                    attrs: dict[str, Any] | None = None, recordings: Sequence[int] | None = None,
                    continues: Sequence[bool] | None = None) -> OfflineDataset:
        """An in-memory dataset (tests, tools) from concatenated arrays and trajectory lengths.

        recordings: each trajectory's recording (default: a recording each); a recording's chunks
                    are its trajectories in the order given.
        continues:  whether each trajectory runs on from the one before it in its recording
                    (default: none does).
        """
        if sum(traj_lengths) != len(rgb):
            raise ValueError(f"trajectory lengths sum to {sum(traj_lengths)}, rgb has {len(rgb)} frames")
        n_traj = len(traj_lengths)
        for name, given in (("recordings", recordings), ("continues", continues)):
            if given is not None and len(given) != n_traj:
                raise ValueError(f"{name} has {len(given)} entries for {n_traj} trajectories")
        starts = np.concatenate([[0], np.cumsum(traj_lengths)[:-1]]).astype(int)
        chunks: dict[int, int] = {}
        infos = []
        for i, (s, n) in enumerate(zip(starts, traj_lengths, strict=True)):
            own: dict[str, Any] = {}
            if recordings is not None:
                r = int(recordings[i])
                own = {"recording": r, "recording_chunk": chunks.get(r, 0),
                       "continues": bool(continues[i]) if continues is not None else False}
                chunks[r] = chunks.get(r, 0) + 1
            infos.append(TrajectoryInfo(f"{GROUP_PREFIX}{i:05d}", int(s), int(n), lighting[i], own))
        attrs = {"image_size": list(rgb.shape[1:3]), "format_version": FORMAT_VERSION, **(attrs or {})}
        return cls(rgb, actions, collisions, odom, infos, attrs)

    @classmethod
    def open(cls, path: str | Path, image_size: int | tuple[int, int] | None = None) -> OfflineDataset:
        """Load every complete trajectory of ``path`` (a dataset folder, or a single-file dataset of
        format 1); DatasetError (one line) on any problem.

        image_size: the size the config expects (an int for square images); a dataset of another
        size is refused rather than silently resized.
        """
        path = Path(path)
        with open_stored(path) as stored:
            attrs = stored.attrs
            size = dataset_image_size(path, attrs)
            if image_size is not None:
                want = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
                if tuple(want) != size:
                    raise DatasetError(
                        f"{path} holds {size[0]}x{size[1]} images but the config expects "
                        f"{want[0]}x{want[1]}; "
                        f"set world.image_size={size[0]} or collect again")
            keys = ("rgb", "action", "collision", "odom", "time")
            arrays: dict[str, list[np.ndarray]] = {k: [] for k in keys}
            infos: list[TrajectoryInfo] = []
            start = 0
            for name in stored.names:
                with stored.trajectory(name) as (where, group):
                    length = check_trajectory(where, name, group, size)
                    for key in arrays:
                        arrays[key].append(read_array(where, name, group, key))
                    group_attrs = {k: plain(v) for k, v in group.attrs.items()}
                infos.append(TrajectoryInfo(name, start, length, str(group_attrs.get("lighting", "")),
                                            group_attrs))
                start += length
        if not infos:
            cut = f" ({', '.join(stored.interrupted)} cut short mid-write)" if stored.interrupted else ""
            raise DatasetError(f"{path} holds no complete trajectory{cut}; collect some with `scaleframe collect`")
        return cls(np.concatenate(arrays["rgb"]), np.concatenate(arrays["action"]),
                   np.concatenate(arrays["collision"]), np.concatenate(arrays["odom"]), infos, attrs, path,
                   np.concatenate(arrays["time"]), stored.interrupted)

    # -- queries -----------------------------------------------------------------------------

    @property
    def num_frames(self) -> int:
        return len(self.rgb)

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.rgb.shape[1]), int(self.rgb.shape[2])

    @property
    def rate_hz(self) -> float:
        return float(self.attrs.get("rate_hz", 5.0))

    def fingerprint(self) -> str:
        """A short hash of what the dataset holds: attributes, trajectory names, lengths, actions."""
        h = hashlib.sha256()
        described = {k: self.attrs[k] for k in sorted(self.attrs) if k in FILE_ATTRS}
        if "format_version" in described:
            # the layout is not the content: a converted dataset keeps its fingerprint, and its bundles
            described["format_version"] = SINGLE_FILE_VERSION
        h.update(json.dumps(described, sort_keys=True, default=str).encode())
        for t in self.trajectories:
            h.update(f"{t.name}:{t.length}:{t.lighting};".encode())
        h.update(np.ascontiguousarray(self.actions).tobytes())
        h.update(np.ascontiguousarray(self.rgb[:: max(1, self.num_frames // 64)]).tobytes())
        return h.hexdigest()[:16]

    def subset(self, traj_ids: list[int] | np.ndarray) -> OfflineDataset:
        """The trajectories at these positions, re-indexed (for held-out splits)."""
        ids = [int(i) for i in traj_ids]
        idx = np.concatenate([np.arange(self.trajectories[i].start, self.trajectories[i].stop) for i in ids])
        infos, start = [], 0
        for i in ids:
            t = self.trajectories[i]
            infos.append(TrajectoryInfo(t.name, start, t.length, t.lighting, t.attrs))
            start += t.length
        arrays = (self.traj_recording[ids], self.traj_chunk[ids], self.traj_continues[ids])
        return OfflineDataset(self.rgb[idx], self.actions[idx], self.collisions[idx], self.odom[idx], infos,
                              self.attrs, self.path, self.times[idx], recording_arrays=arrays)

    def load_gt_pose(self) -> np.ndarray:
        """Ground-truth poses float32 [N, 3], for diagnostics and plots only (never for training)."""
        if self.path is None:
            raise DatasetError("this dataset was built in memory and has no ground truth")
        poses = []
        with open_stored(self.path) as stored:
            for t in self.trajectories:
                with stored.trajectory(t.name) as (where, group):
                    poses.append(read_array(where, t.name, group, "gt_pose"))
        return np.concatenate(poses)


def _recordings(trajectories: list[TrajectoryInfo]) -> tuple[list[int], list[int], list[bool]]:
    """(recording, chunk, continues) of each trajectory from its attributes; one without a
    recording gets a number of its own, after every stored one."""
    stored = [t.attrs.get("recording") for t in trajectories]
    fresh = max((int(r) for r in stored if r is not None), default=-1) + 1
    recording, chunk, continues = [], [], []
    for t, r in zip(trajectories, stored, strict=True):
        if r is None:
            recording.append(fresh)
            fresh += 1
            chunk.append(0)
            continues.append(False)
        else:
            recording.append(int(r))
            chunk.append(int(t.attrs.get("recording_chunk", 0)))
            continues.append(bool(t.attrs.get("continues", False)))
    return recording, chunk, continues


# -- the two layouts -----------------------------------------------------------------------------


@dataclass
class StoredDataset:
    """A dataset on disk, in either layout: its root attributes and trajectory names, unread."""

    path: Path
    attrs: dict[str, Any]
    names: list[str]  # the complete trajectories, in index order
    interrupted: list[str]  # trajectories cut short mid-write, ignored
    file: h5py.File | None = None  # format 1: the one open file; format 2: None

    @contextmanager
    def trajectory(self, name: str) -> Iterator[tuple[Path, h5py.Group]]:
        """(the file it is in, the group holding its arrays and attributes)."""
        if self.file is not None:
            try:
                group = self.file[name]
            except (KeyError, OSError) as exc:
                raise DatasetError(f"{self.path}: {name} cannot be read, the file may be truncated "
                                   f"({one_line(exc)}); `scaleframe data convert` copies the readable "
                                   "trajectories into a dataset folder") from None
            yield self.path, group
            return
        with open_trajectory_file(self.path / (name + TRAJ_SUFFIX), self.path) as f:
            yield Path(f.filename), f


@contextmanager
def open_stored(path: Path) -> Iterator[StoredDataset]:
    """The dataset at ``path``, its format version checked; DatasetError (one line) if it is none."""
    if path.is_dir():
        yield _stored_folder(path)
        return
    with _open_h5(path) as f:
        attrs = {k: plain(v) for k, v in f.attrs.items()}
        _check_attrs(path, attrs, SINGLE_FILE_VERSION)
        names, interrupted = [], []
        for name in sorted(f):
            try:
                complete = name.startswith(GROUP_PREFIX) and bool(f[name].attrs.get("complete", False))
            except (KeyError, OSError):
                complete = name.startswith(GROUP_PREFIX)  # damaged: reading it says so, converting skips it
            if complete:
                names.append(name)
            elif name.startswith((GROUP_PREFIX, PARTIAL_PREFIX)):
                interrupted.append(GROUP_PREFIX + name.split("_", 1)[1])
        yield StoredDataset(path, attrs, names, interrupted, f)


def _stored_folder(path: Path) -> StoredDataset:
    entries = os.listdir(path)
    complete = sorted(int(m.group(1)) for m in map(TRAJ_FILE.match, entries) if m)
    cut = sorted(int(m.group(1)) for m in map(TEMP_TRAJ_FILE.match, entries) if m)
    interrupted = [group_name(i) for i in sorted(set(cut) - set(complete))]
    if not (path / ATTRS_FILE).exists() and not complete and all(is_temporary(n) for n in entries):
        # a writer was stopped before it had written anything
        cut_note = f" ({', '.join(interrupted)} cut short mid-write)" if interrupted else ""
        raise DatasetError(f"{path} holds no complete trajectory{cut_note}; collect some with "
                           "`scaleframe collect`")
    attrs = read_attrs(path)
    _check_attrs(path, attrs, FORMAT_VERSION)
    return StoredDataset(path, attrs, [group_name(i) for i in complete], interrupted)


def read_attrs(folder: Path) -> dict[str, Any]:
    """The root attributes of a dataset folder (``attrs.json``)."""
    where = folder / ATTRS_FILE
    if not where.exists():
        raise DatasetError(f"{folder} is a folder but not a scaleframe dataset (it has no {ATTRS_FILE}); "
                           "datasets are written by `scaleframe collect`")
    return read_json_object(where, DatasetError, "restore it from a trajectory file's attributes or collect again")


def _check_attrs(path: Path, attrs: dict[str, Any], version: int) -> None:
    missing = [a for a in FILE_ATTRS if a not in attrs]
    if missing:
        raise DatasetError(f"{path} is not a scaleframe dataset: attribute(s) {', '.join(missing)} "
                           "missing; collect it with `scaleframe collect`")
    if attrs["format_version"] != version:
        layout = "folder" if version == FORMAT_VERSION else "single file"
        raise DatasetError(f"{path} is a {layout} of format version {attrs['format_version']}; this "
                           f"scaleframe reads folders of version {FORMAT_VERSION} and single files of "
                           f"version {SINGLE_FILE_VERSION}")


def dataset_image_size(path: Path, attrs: dict[str, Any]) -> tuple[int, int]:
    """(H, W) from the root attributes (an int stands for a square image)."""
    size = tuple(int(s) for s in np.atleast_1d(attrs["image_size"]))
    if len(size) not in (1, 2):
        raise DatasetError(f"{path}: image_size = {attrs['image_size']} is not [H, W]; collect again")
    return (size * 2) if len(size) == 1 else (size[0], size[1])


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(f"dataset {path} does not exist; check the path or run `scaleframe collect`")
    if not h5py.is_hdf5(path):
        raise DatasetError(f"{path} is not an HDF5 file or a dataset folder; datasets are written by "
                           "`scaleframe collect`")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path} cannot be read, it may be truncated ({one_line(exc)}); collect it again"
                           ) from None


def open_trajectory_file(where: Path, folder: Path) -> h5py.File:
    """One trajectory's file of a dataset folder, open for reading."""
    try:
        return h5py.File(where, "r")
    except OSError as exc:
        if not where.exists():
            raise DatasetError(f"{where} is gone from {folder} since it was listed; open the dataset again"
                               ) from None
        raise DatasetError(f"{where} cannot be read, it may be truncated ({one_line(exc)}); move it out of "
                           f"{folder} to use the other trajectories (`scaleframe collect` with the same "
                           "--out drives it again)") from None


def check_trajectory(where: Path, name: str, group: h5py.Group, size: tuple[int, int]) -> int:
    """The trajectory's length, once its arrays are there with the format's shapes and dtypes."""
    lengths = {}
    for key, (dtype, trailing) in FIELDS.items():
        try:
            ds = group[key] if key in group else None
        except (KeyError, OSError) as exc:
            raise DatasetError(f"{where}: {name}/{key} cannot be read, the file may be truncated "
                               f"({one_line(exc)})") from None
        if ds is None:
            raise DatasetError(f"{where}: trajectory {name} has no '{key}' array; the file is not a "
                               "complete scaleframe dataset")
        want = (*size, 3) if key == "rgb" else trailing
        if tuple(ds.shape[1:]) != tuple(want):
            raise DatasetError(f"{where}: {name}/{key} has shape {ds.shape}, expected [T, "
                               f"{', '.join(map(str, want))}]".replace("[T, ]", "[T]"))
        if ds.dtype != np.dtype(dtype):
            raise DatasetError(f"{where}: {name}/{key} has dtype {ds.dtype}, expected {dtype}")
        lengths[key] = ds.shape[0]
    if len(set(lengths.values())) != 1:
        raise DatasetError(f"{where}: trajectory {name} has arrays of different lengths {lengths}")
    return int(lengths["rgb"])


def read_array(where: Path, name: str, group: h5py.Group, key: str) -> np.ndarray:
    """One array of one trajectory, whole."""
    try:
        return group[key][()]
    except (OSError, KeyError) as exc:
        raise DatasetError(f"{where}: {name}/{key} cannot be read, the file may be truncated "
                           f"({one_line(exc)})") from None
