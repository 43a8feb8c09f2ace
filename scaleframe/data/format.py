"""The dataset's on-disk layout, in one place.

A dataset is a **folder**, one per scenario (``data/garden``)::

    data/garden/
        attrs.json          root attributes, JSON: scenario, world seed, rate, image size, camera
                            field of view, robot limits, format version (2), and what the collection
                            adds (``collect_seed``, ``collect_config``)
        traj_00000.h5       one HDF5 file per complete trajectory
        traj_00001.h5
        .traj_00002.h5.partial   a trajectory being written (or cut short by a kill): never read

Each ``traj_NNNNN.h5`` holds arrays of equal length T at its root::

    rgb        uint8   [T, H, W, 3]   RGB frames, chunked per 16 frames, gzip-compressed
    odom       float32 [T, 3]         wheel-odometry pose (x, y, yaw), integrated, drifts
    action     float32 [T, 2]         command sent after frame t: (v m/s, w rad/s)
    collision  bool    [T]            the action at t ended in a collision
    time       float64 [T]            seconds since the trajectory started
    gt_pose    float32 [T, 3]         ground-truth pose, for diagnostics and evaluation only:
                                      the training code never reads it

and as root attributes its lighting, seed, index, length, ``complete = True``, and a copy of the
dataset's root attributes, so that a file copied elsewhere describes itself. A trajectory written
by a collection (``scaleframe collect``, ``collect --teleop``) is a chunk of a continuous recording
and says where in it: ``recording`` (int), ``recording_chunk`` (int, its 0-based order in the
recording) and ``continues`` (bool: its first frame is one control step after the last frame of
the chunk before, nothing left out); see :mod:`scaleframe.data.collect`.

Files only ever appear by a rename: a trajectory is written whole under a hidden ``.partial`` name,
closed, fsynced, then renamed to ``traj_NNNNN.h5``; ``attrs.json`` is replaced the same way. A kill
at any instant therefore leaves every completed trajectory readable, and at most one leftover
``.partial`` file, which readers ignore and the next writer removes. The listing of ``traj_*.h5``
files is the dataset: there is no index to fall out of date.

Format version 1, one HDF5 file with root attributes and one group ``traj_NNNNN`` per trajectory
(``complete = True`` set last), is still read; ``scaleframe data convert OLD.h5 NEW_DIR`` turns it
into a folder, and nothing writes into it any more.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from scaleframe.errors import ConfigError

FORMAT_VERSION = 2
SINGLE_FILE_VERSION = 1  # the old layout: one HDF5 file, one group per trajectory
GROUP_PREFIX = "traj_"
PARTIAL_PREFIX = "partial_"  # format 1: a group being written; renamed to traj_ when complete
FRAME_CHUNK = 16

ATTRS_FILE = "attrs.json"
TRAJ_SUFFIX = ".h5"
TEMP_SUFFIX = ".partial"  # a hidden file being written: ".<final name>.partial"
TRAJ_FILE = re.compile(rf"^{GROUP_PREFIX}(\d{{5,}}){re.escape(TRAJ_SUFFIX)}$")
TEMP_TRAJ_FILE = re.compile(rf"^\.{GROUP_PREFIX}(\d{{5,}}){re.escape(TRAJ_SUFFIX + TEMP_SUFFIX)}$")

FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    # name: (dtype, trailing shape; rgb's is (H, W, 3) and checked against the image size)
    "rgb": ("uint8", (-1, -1, 3)),
    "odom": ("float32", (3,)),
    "action": ("float32", (2,)),
    "collision": ("bool", ()),
    "time": ("float64", ()),
    "gt_pose": ("float32", (3,)),
}

#: root attributes every dataset has
FILE_ATTRS = ("format_version", "scenario", "world_seed", "rate_hz", "image_size", "camera_fov_deg",
              "v_max", "w_max")
#: attributes every trajectory has (on its file's root, or on its group in format 1)
GROUP_ATTRS = ("lighting", "seed", "index", "length", "complete")


class DatasetError(ConfigError):
    """A dataset is missing, unreadable, or not what the config expects (exit code 2)."""


def group_name(index: int) -> str:
    """The trajectory's name: its group in format 1, its file's stem in format 2."""
    return f"{GROUP_PREFIX}{index:05d}"


def traj_file_name(index: int) -> str:
    return group_name(index) + TRAJ_SUFFIX


def temp_name(final: str) -> str:
    """The hidden name a file is written under before it is renamed to ``final``."""
    return f".{final}{TEMP_SUFFIX}"


def is_temporary(name: str) -> bool:
    return name.startswith(".") and name.endswith(TEMP_SUFFIX)


def plain(value: Any) -> Any:
    """An attribute value as JSON holds it (HDF5 hands back numpy scalars, arrays and bytes)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value
