"""The offline dataset: its HDF5 format, writer, reader, goal relabelling and tools."""

from scaleframe.data.format import FORMAT_VERSION, DatasetError
from scaleframe.data.reader import OfflineDataset, TrajectoryInfo
from scaleframe.data.relabel import RelabelConfig, RelabelledPairs, RelabelledSampler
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
