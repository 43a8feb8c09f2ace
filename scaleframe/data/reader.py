"""Reading a dataset for training and tools: every complete trajectory, validated, in memory.

Frames are addressed by a **global frame index** over all trajectories in file order, so that
frozen features can be computed once per frame and looked up by index. Ground truth
(``gt_pose``) is never loaded here: ``load_gt_pose`` exists for diagnostics and plots only.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from scaleframe.data.format import FIELDS, FILE_ATTRS, FORMAT_VERSION, GROUP_PREFIX, DatasetError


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


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode()
    return value


class OfflineDataset:
    """All complete trajectories of a dataset, concatenated along the global frame index.

    Arrays (length N = ``num_frames``): ``rgb`` uint8 [N, H, W, 3], ``actions`` float32 [N, 2],
    ``collisions`` bool [N], ``odom`` float32 [N, 3], ``traj_id`` int64 [N] (position in
    ``trajectories``), ``step`` int64 [N] (index within its trajectory).
    """

    def __init__(self, rgb: np.ndarray, actions: np.ndarray, collisions: np.ndarray, odom: np.ndarray,
                 trajectories: list[TrajectoryInfo], attrs: dict[str, Any], path: Path | None = None,
                 times: np.ndarray | None = None) -> None:
        self.rgb = rgb
        self.actions = actions.astype(np.float32, copy=False)
        self.collisions = collisions.astype(bool, copy=False)
        self.odom = odom.astype(np.float32, copy=False)
        self.times = times if times is not None else np.zeros(len(rgb))
        self.trajectories = trajectories
        self.attrs = attrs
        self.path = path
        lengths = [t.length for t in trajectories]
        self.traj_id = np.repeat(np.arange(len(trajectories), dtype=np.int64), lengths)
        self.step = np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]) if lengths else \
            np.zeros(0, dtype=np.int64)
        self.traj_start = np.array([t.start for t in trajectories], dtype=np.int64)
        self.traj_length = np.array(lengths, dtype=np.int64)

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def from_arrays(cls, rgb: np.ndarray, traj_lengths: list[int], actions: np.ndarray,
                    collisions: np.ndarray, odom: np.ndarray, lighting: list[str],
                    attrs: dict[str, Any] | None = None) -> OfflineDataset:
        """An in-memory dataset (tests, tools) from concatenated arrays and trajectory lengths."""
        if sum(traj_lengths) != len(rgb):
            raise ValueError(f"trajectory lengths sum to {sum(traj_lengths)}, rgb has {len(rgb)} frames")
        starts = np.concatenate([[0], np.cumsum(traj_lengths)[:-1]]).astype(int)
        infos = [TrajectoryInfo(f"{GROUP_PREFIX}{i:05d}", int(s), int(n), lighting[i])
                 for i, (s, n) in enumerate(zip(starts, traj_lengths, strict=True))]
        attrs = {"image_size": list(rgb.shape[1:3]), "format_version": FORMAT_VERSION, **(attrs or {})}
        return cls(rgb, actions, collisions, odom, infos, attrs)

    @classmethod
    def open(cls, path: str | Path, image_size: int | tuple[int, int] | None = None) -> OfflineDataset:
        """Load every complete trajectory of ``path``; DatasetError (one line) on any problem.

        image_size: the size the config expects (an int for square images); a dataset of another
        size is refused rather than silently resized.
        """
        path = Path(path)
        with _open_h5(path) as f:
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
            missing = [a for a in FILE_ATTRS if a not in attrs]
            if missing:
                raise DatasetError(f"{path} is not a scaleframe dataset: attribute(s) {', '.join(missing)} "
                                   "missing; collect it with `scaleframe collect`")
            if attrs["format_version"] != FORMAT_VERSION:
                raise DatasetError(f"{path} has format version {attrs['format_version']}, this scaleframe "
                                   f"reads version {FORMAT_VERSION}")
            size = tuple(int(s) for s in np.atleast_1d(attrs["image_size"]))
            size = size * 2 if len(size) == 1 else size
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
            names = sorted(n for n in f if n.startswith(GROUP_PREFIX))
            for name in names:
                group = f[name]
                if not group.attrs.get("complete", False):
                    continue
                length = _check_group(path, name, group, size)
                for key in arrays:
                    arrays[key].append(_read(path, name, group, key))
                group_attrs = {k: _plain(v) for k, v in group.attrs.items()}
                infos.append(TrajectoryInfo(name, start, length, str(group_attrs.get("lighting", "")),
                                            group_attrs))
                start += length
        if not infos:
            raise DatasetError(f"{path} holds no complete trajectory; collect some with `scaleframe collect`")
        return cls(np.concatenate(arrays["rgb"]), np.concatenate(arrays["action"]),
                   np.concatenate(arrays["collision"]), np.concatenate(arrays["odom"]), infos, attrs, path,
                   np.concatenate(arrays["time"]))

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
        h.update(json.dumps({k: self.attrs[k] for k in sorted(self.attrs) if k in FILE_ATTRS},
                            sort_keys=True, default=str).encode())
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
        return OfflineDataset(self.rgb[idx], self.actions[idx], self.collisions[idx], self.odom[idx], infos,
                              self.attrs, self.path, self.times[idx])

    def load_gt_pose(self) -> np.ndarray:
        """Ground-truth poses float32 [N, 3], for diagnostics and plots only (never for training)."""
        if self.path is None:
            raise DatasetError("this dataset was built in memory and has no ground truth")
        with _open_h5(self.path) as f:
            poses = [_read(self.path, t.name, f[t.name], "gt_pose") for t in self.trajectories]
        return np.concatenate(poses)


def _open_h5(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(f"dataset {path} does not exist; check the path or run `scaleframe collect`")
    if not h5py.is_hdf5(path):
        raise DatasetError(f"{path} is not an HDF5 file; datasets are written by `scaleframe collect`")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{path} cannot be read, it may be truncated ({exc}); collect it again") from None


def _check_group(path: Path, name: str, group: h5py.Group, size: tuple[int, int]) -> int:
    lengths = {}
    for key, (dtype, trailing) in FIELDS.items():
        if key not in group:
            raise DatasetError(f"{path}: trajectory {name} has no '{key}' array; the file is not a complete "
                               "scaleframe dataset")
        ds = group[key]
        want = (*size, 3) if key == "rgb" else trailing
        if tuple(ds.shape[1:]) != tuple(want):
            raise DatasetError(f"{path}: {name}/{key} has shape {ds.shape}, expected [T, "
                               f"{', '.join(map(str, want))}]".replace("[T, ]", "[T]"))
        if ds.dtype != np.dtype(dtype):
            raise DatasetError(f"{path}: {name}/{key} has dtype {ds.dtype}, expected {dtype}")
        lengths[key] = ds.shape[0]
    if len(set(lengths.values())) != 1:
        raise DatasetError(f"{path}: trajectory {name} has arrays of different lengths {lengths}")
    return int(lengths["rgb"])


def _read(path: Path, name: str, group: h5py.Group, key: str) -> np.ndarray:
    try:
        return group[key][()]
    except (OSError, KeyError) as exc:
        raise DatasetError(f"{path}: {name}/{key} cannot be read, the file may be truncated ({exc})"
                           ) from None
