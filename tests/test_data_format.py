"""The dataset file: whole trajectories, readable after a kill, one-line errors on bad files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from data_fixtures import ATTRS, make_trajectory

from scaleframe.data import DatasetError, DatasetWriter, OfflineDataset


def write(path: Path, lengths: list[int], size: int = 8) -> None:
    with DatasetWriter(path, {**ATTRS, "image_size": [size, size]}) as w:
        for i, n in enumerate(lengths):
            w.write(make_trajectory(i, n, size, "morning" if i % 2 == 0 else "afternoon"))


def test_round_trip_keeps_every_array_and_the_global_index(tmp_path):
    path = tmp_path / "d.h5"
    write(path, [5, 7, 3])
    ds = OfflineDataset.open(path, image_size=8)
    assert ds.num_frames == 15 and [t.length for t in ds.trajectories] == [5, 7, 3]
    assert [t.lighting for t in ds.trajectories] == ["morning", "afternoon", "morning"]
    assert ds.traj_id.tolist() == [0] * 5 + [1] * 7 + [2] * 3
    assert ds.step[5:12].tolist() == list(range(7))
    expected = make_trajectory(1, 7)
    np.testing.assert_array_equal(ds.rgb[5:12], expected.rgb)
    np.testing.assert_allclose(ds.actions[5:12], expected.action.astype(np.float32))
    with h5py.File(path) as f:
        assert f["traj_00001/rgb"].chunks[0] == 7 and f["traj_00001/rgb"].compression == "gzip"
        assert f.attrs["scenario"] == "garden" and f["traj_00001"].attrs["lighting"] == "afternoon"


def test_resumed_writer_refuses_other_settings_and_sees_what_is_there(tmp_path):
    path = tmp_path / "d.h5"
    write(path, [4, 4])
    with DatasetWriter(path, {**ATTRS, "image_size": [8, 8]}) as w:
        assert w.indices() == {0, 1}
        with pytest.raises(DatasetError, match="already holds traj_00001"):
            w.write(make_trajectory(1, 4))
    with pytest.raises(DatasetError, match=r"collected with scenario = 'garden', not 'plaza'"):
        DatasetWriter(path, {**ATTRS, "scenario": "plaza", "image_size": [8, 8]})


WRITER_LOOP = """
import sys
sys.path.insert(0, {tests!r})
from data_fixtures import ATTRS, make_trajectory
from scaleframe.data import DatasetWriter
w = DatasetWriter({path!r}, {{**ATTRS, "image_size": [32, 32]}})
i = max(w.indices(), default=-1) + 1
while True:
    w.write(make_trajectory(i, 60, 32))
    print(i, flush=True)
    i += 1
"""


@pytest.mark.slow
def test_file_stays_readable_after_kill_9_mid_write(tmp_path):
    path = tmp_path / "d.h5"
    script = WRITER_LOOP.format(tests=str(Path(__file__).parent), path=str(path))
    for round_ in range(4):
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        for _ in range(2 + round_):  # wait for a few completed trajectories, then kill mid-write
            proc.stdout.readline()
        time.sleep(0.003 * round_)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        ds = OfflineDataset.open(path)
        names = [t.name for t in ds.trajectories]
        assert names == [f"traj_{i:05d}" for i in range(len(names))]  # no gap, no duplicate
        assert all(t.length == 60 for t in ds.trajectories)


def test_not_hdf5_truncated_missing_field_and_wrong_size_are_one_line_errors(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    with pytest.raises(DatasetError, match=r"notes\.h5 is not an HDF5 file"):
        OfflineDataset.open(text)
    with pytest.raises(DatasetError, match=r"missing\.h5 does not exist"):
        OfflineDataset.open(tmp_path / "missing.h5")

    good = tmp_path / "good.h5"
    write(good, [30, 30], size=16)
    with pytest.raises(DatasetError, match=r"holds 16x16 images but the config expects 64x64"):
        OfflineDataset.open(good, image_size=64)

    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"truncated\.h5 .*truncated"):
        OfflineDataset.open(truncated)

    with h5py.File(good, "a") as f:
        del f["traj_00001/odom"]
    with pytest.raises(DatasetError, match=r"traj_00001 has no 'odom' array"):
        OfflineDataset.open(good)

    bare = tmp_path / "bare.h5"
    with h5py.File(bare, "w") as f:
        f.create_group("traj_00000")
    with pytest.raises(DatasetError, match="not a scaleframe dataset"):
        OfflineDataset.open(bare)
