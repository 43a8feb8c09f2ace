"""The dataset's HDF5 layout, in one place.

One file per scenario. Root attributes describe the collection (scenario, world seed, rate, image
size, camera field of view, robot limits, format version). One group per trajectory, named
``traj_NNNNN``, holding arrays of equal length T::

    rgb        uint8   [T, H, W, 3]   RGB frames, chunked per 16 frames, gzip-compressed
    odom       float32 [T, 3]         wheel-odometry pose (x, y, yaw), integrated, drifts
    action     float32 [T, 2]         command sent after frame t: (v m/s, w rad/s)
    collision  bool    [T]            the action at t ended in a collision
    time       float64 [T]            seconds since the trajectory started
    gt_pose    float32 [T, 3]         ground-truth pose, for diagnostics and evaluation only:
                                      the training code never reads it

A group's attributes: its lighting, seed, index, length, and ``complete = True``, which is set
last: a group without it is an interrupted write and is ignored by readers.
"""

from __future__ import annotations

from scaleframe.errors import ConfigError

FORMAT_VERSION = 1
GROUP_PREFIX = "traj_"
PARTIAL_PREFIX = "partial_"  # a trajectory being written; renamed to traj_ when complete
FRAME_CHUNK = 16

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
#: attributes every trajectory group has
GROUP_ATTRS = ("lighting", "seed", "index", "length", "complete")


class DatasetError(ConfigError):
    """A dataset file is missing, unreadable, or not what the config expects (exit code 2)."""


def group_name(index: int) -> str:
    return f"{GROUP_PREFIX}{index:05d}"
