"""The offline dataset: its on-disk format, writer, reader, goal relabelling and tools."""

from typing import Any

from scaleframe.data.format import FORMAT_VERSION, DatasetError
from scaleframe.data.reader import OfflineDataset, TrajectoryInfo
from scaleframe.data.writer import DatasetWriter, Trajectory

__all__ = [
    "FORMAT_VERSION",
    "DatasetError",
    "DatasetWriter",
    "OfflineDataset",
    "RelabelConfig",
    "RelabelledPairs",
    "RelabelledSampler",
    "Trajectory",
    "TrajectoryInfo",
]

_RELABEL = ("RelabelConfig", "RelabelledPairs", "RelabelledSampler")


def __getattr__(name: str) -> Any:
    # relabelling needs torch: loaded when asked for, so that writing and reading a dataset do not
    if name in _RELABEL:
        from scaleframe.data import relabel

        return getattr(relabel, name)
    raise AttributeError(f"module 'scaleframe.data' has no attribute {name!r}")
