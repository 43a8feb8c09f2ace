"""``scaleframe data convert``: a single-file dataset (format 1) copied into a dataset folder.

The old file is only read. Each complete trajectory is copied whole through
:class:`~scaleframe.data.writer.DatasetWriter`, so a conversion that is stopped can be run again and
copies what is missing; the converted dataset has the same fingerprint as the old file, so bundles,
maps and training runs made from the old file accept it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from scaleframe.data.format import FIELDS, FILE_ATTRS, GROUP_ATTRS, GROUP_PREFIX, DatasetError, plain
from scaleframe.data.reader import check_trajectory, dataset_image_size, open_stored, read_array
from scaleframe.data.writer import DatasetWriter, Trajectory


def convert_single_file(old: str | Path, new: str | Path) -> dict[str, Any]:
    """Copy every complete trajectory of the format-1 file ``old`` into the folder ``new``.

    Returns counts and names: ``copied``, ``already_there``, ``frames`` (copied),
    ``interrupted`` (cut short in the old file, not copied), ``unreadable`` (damaged in the old
    file, not copied; the others are).
    """
    old, new = Path(old), Path(new)
    if old.is_dir():
        raise DatasetError(f"{old} is already a dataset folder; there is nothing to convert")
    if new.exists() and old.exists() and new.samefile(old):
        raise DatasetError(f"convert writes a new folder beside {old}, e.g. {old.with_suffix('')}; "
                           "give that folder as NEW_DIR")
    out: dict[str, Any] = {"copied": 0, "already_there": 0, "frames": 0, "unreadable": []}
    with open_stored(old) as stored:
        size = dataset_image_size(old, stored.attrs)
        attrs = {k: v for k, v in stored.attrs.items() if k != "format_version"}
        out["interrupted"] = stored.interrupted
        with DatasetWriter(new, attrs) as writer:
            have = writer.indices()
            for name in stored.names:
                index = int(name[len(GROUP_PREFIX):])
                if index in have:
                    out["already_there"] += 1
                    continue
                try:
                    with stored.trajectory(name) as (where, group):
                        check_trajectory(where, name, group, size)
                        arrays = {key: read_array(where, name, group, key) for key in FIELDS}
                        traj_attrs = {k: plain(v) for k, v in group.attrs.items()}
                except DatasetError:
                    out["unreadable"].append(name)  # the rest of the file is still worth having
                    continue
                own = {k: v for k, v in traj_attrs.items() if k not in FILE_ATTRS and k not in GROUP_ATTRS}
                writer.write(Trajectory(index=index, **arrays, lighting=str(traj_attrs.get("lighting", "")),
                                        seed=int(traj_attrs.get("seed", 0)), attrs=own))
                out["copied"] += 1
                out["frames"] += len(arrays["rgb"])
    return out
