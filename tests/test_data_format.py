"""The dataset folder: whole trajectories, readable after a kill at any instant, the old single file
still read and converted, one-line errors on bad paths and files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from data_fixtures import ATTRS, make_noisy_trajectory, make_trajectory, write_single_file

from scaleframe.cli import main
from scaleframe.data import DatasetError, DatasetWriter, OfflineDataset, Trajectory


def write(path: Path, lengths: list[int], size: int = 8) -> None:
    with DatasetWriter(path, {**ATTRS, "image_size": [size, size]}) as w:
        for i, n in enumerate(lengths):
            w.write(make_trajectory(i, n, size, "morning" if i % 2 == 0 else "afternoon"))


def test_round_trip_keeps_every_array_and_the_global_index(tmp_path):
    path = tmp_path / "garden"
    write(path, [5, 7, 3])
    assert sorted(os.listdir(path)) == ["attrs.json", "traj_00000.h5", "traj_00001.h5", "traj_00002.h5"]
    ds = OfflineDataset.open(path, image_size=8)
    assert ds.num_frames == 15 and [t.length for t in ds.trajectories] == [5, 7, 3]
    assert [t.name for t in ds.trajectories] == ["traj_00000", "traj_00001", "traj_00002"]
    assert [t.lighting for t in ds.trajectories] == ["morning", "afternoon", "morning"]
    assert ds.traj_id.tolist() == [0] * 5 + [1] * 7 + [2] * 3
    assert ds.step[5:12].tolist() == list(range(7))
    expected = make_trajectory(1, 7)
    np.testing.assert_array_equal(ds.rgb[5:12], expected.rgb)
    np.testing.assert_allclose(ds.actions[5:12], expected.action.astype(np.float32))
    np.testing.assert_allclose(ds.load_gt_pose()[5:12], expected.gt_pose)
    assert json.loads((path / "attrs.json").read_text())["format_version"] == 2
    assert ds.attrs["scenario"] == "garden" and ds.attrs["image_size"] == [8, 8]
    with h5py.File(path / "traj_00001.h5") as f:  # the group of format 1, now a file's root
        assert f["rgb"].chunks[0] == 7 and f["rgb"].compression == "gzip"
        assert f.attrs["lighting"] == "afternoon" and f.attrs["scenario"] == "garden" and f.attrs["complete"]


def test_resumed_writer_refuses_other_settings_and_sees_what_is_there(tmp_path):
    path = tmp_path / "garden"
    write(path, [4, 6])
    with DatasetWriter(path, {**ATTRS, "image_size": [8, 8]}) as w:
        assert w.indices() == {0, 1} and w.lengths() == {0: 4, 1: 6}
        with pytest.raises(DatasetError, match="already holds traj_00001"):
            w.write(make_trajectory(1, 4))
        w.write(make_trajectory(5, 2))
    with pytest.raises(DatasetError, match=r"collected with scenario = 'garden', not 'plaza'"):
        DatasetWriter(path, {**ATTRS, "scenario": "plaza", "image_size": [8, 8]})
    with pytest.raises(DatasetError, match=r"collected with image_size = \[8, 8\], not \[16, 16\]"):
        DatasetWriter(path, {**ATTRS, "image_size": [16, 16]})
    assert [t.name for t in OfflineDataset.open(path).trajectories] == ["traj_00000", "traj_00001",
                                                                        "traj_00005"]


def test_set_attr_replaces_the_root_attributes_whole(tmp_path):
    path = tmp_path / "garden"
    with DatasetWriter(path, ATTRS) as w:
        w.set_attr("collect_seed", np.int64(3))
        w.set_attr("collect_config", "seed = 3\n")
    assert sorted(os.listdir(path)) == ["attrs.json"]  # no temporary left beside it
    attrs = json.loads((path / "attrs.json").read_text())
    assert attrs["collect_seed"] == 3 and attrs["collect_config"] == "seed = 3\n"
    with DatasetWriter(path, ATTRS) as w:
        assert w.attrs["collect_seed"] == 3


def test_second_writer_on_the_same_folder_is_refused(tmp_path):
    path = tmp_path / "garden"
    with DatasetWriter(path, ATTRS):
        with pytest.raises(DatasetError, match="open in another writer"):
            DatasetWriter(path, ATTRS)
    DatasetWriter(path, ATTRS).close()  # free again once the first one is closed


def test_leftover_partial_files_are_ignored_by_readers_and_removed_by_the_next_writer(tmp_path, capsys):
    path = tmp_path / "garden"
    write(path, [4, 4])
    (path / ".traj_00002.h5.partial").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)  # cut short
    (path / ".attrs.json.partial").write_text('{"scena')
    ds = OfflineDataset.open(path)
    assert [t.name for t in ds.trajectories] == ["traj_00000", "traj_00001"]
    assert ds.interrupted == ["traj_00002"]

    assert main(["data", "info", str(path)]) == 0  # what a kill mid-write leaves, as `data info` shows it
    out = capsys.readouterr().out
    assert "2 trajectories, 8 frames" in out
    assert "interrupted: traj_00002 cut short mid-write, not counted" in out

    with DatasetWriter(path, ATTRS) as w:
        assert w.indices() == {0, 1}
        assert sorted(os.listdir(path)) == ["attrs.json", "traj_00000.h5", "traj_00001.h5"]
        w.write(make_trajectory(2, 3))
    assert OfflineDataset.open(path).interrupted == []


def test_single_file_dataset_of_format_1_is_still_read(tmp_path):
    old = tmp_path / "garden.h5"
    trajs = [make_noisy_trajectory(i) for i in range(3)]
    write_single_file(old, trajs, partial=make_noisy_trajectory(3), attrs={"image_size": [16, 16]})
    ds = OfflineDataset.open(old, image_size=16)
    assert [t.name for t in ds.trajectories] == ["traj_00000", "traj_00001", "traj_00002"]
    assert ds.interrupted == ["traj_00003"] and ds.attrs["format_version"] == 1
    np.testing.assert_array_equal(ds.rgb, np.concatenate([t.rgb for t in trajs]))
    np.testing.assert_allclose(ds.load_gt_pose(), np.concatenate([t.gt_pose for t in trajs]))


def test_convert_copies_a_single_file_into_a_folder_with_the_same_contents_and_fingerprint(tmp_path, capsys):
    old, new = tmp_path / "garden.h5", tmp_path / "garden"
    trajs = [make_noisy_trajectory(i) for i in range(4)]
    write_single_file(old, trajs, partial=make_noisy_trajectory(4),
                      attrs={"image_size": [16, 16], "collect_seed": 3})
    before = old.read_bytes()

    with pytest.raises(DatasetError, match=r"garden\.h5 is a single-file dataset .*`scaleframe data "
                                           r"convert .*garden\.h5 .*garden`"):
        DatasetWriter(old, {**ATTRS, "image_size": [16, 16]})  # nothing writes into the old layout
    assert main(["data", "convert", str(old), str(new)]) == 0
    line = capsys.readouterr().out.strip()
    assert "4 trajectories copied" in line and "cut short mid-write: traj_00004" in line and "\n" not in line
    assert old.read_bytes() == before

    a, b = OfflineDataset.open(old), OfflineDataset.open(new)
    assert b.attrs["format_version"] == 2 and b.attrs["collect_seed"] == 3
    assert a.fingerprint() == b.fingerprint()  # bundles and maps made from the old file accept the new
    assert [t.name for t in a.trajectories] == [t.name for t in b.trajectories]
    for key in ("rgb", "actions", "collisions", "odom", "times"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    np.testing.assert_array_equal(a.load_gt_pose(), b.load_gt_pose())
    assert b.trajectories[2].attrs["seed"] == 2 and b.trajectories[1].lighting == "afternoon"

    (new / "traj_00003.h5").unlink()  # as a conversion stopped before its last trajectory leaves it
    assert main(["data", "convert", str(old), str(new)]) == 0
    assert "1 trajectories copied" in capsys.readouterr().out
    assert OfflineDataset.open(new).fingerprint() == a.fingerprint()


def test_convert_leaves_out_a_damaged_trajectory_and_says_so(tmp_path, capsys):
    old, new = tmp_path / "garden.h5", tmp_path / "garden"
    write_single_file(old, [make_noisy_trajectory(i) for i in range(3)], attrs={"image_size": [16, 16]})
    with h5py.File(old, "a") as f:  # a gzip chunk of trajectory 1's frames, as a disk fault leaves it
        del f["traj_00001/rgb"]
        f["traj_00001"].create_dataset("rgb", data=make_noisy_trajectory(1).rgb, chunks=(4, 16, 16, 3),
                                       compression="gzip")
        offset = f["traj_00001/rgb"].id.get_chunk_info(0).byte_offset
    with open(old, "r+b") as raw:
        raw.seek(offset)
        raw.write(b"\xff" * 64)
    with pytest.raises(DatasetError, match=r"garden\.h5: traj_00001/rgb cannot be read"):
        OfflineDataset.open(old)
    assert main(["data", "convert", str(old), str(new)]) == 1  # the rest is converted; exit 1 says not all
    out = capsys.readouterr().out
    assert "2 trajectories copied" in out and "left out, unreadable: traj_00001" in out
    assert [t.name for t in OfflineDataset.open(new).trajectories] == ["traj_00000", "traj_00002"]


def test_out_path_that_is_a_file_or_lies_under_one_is_refused_before_writing(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me")
    with pytest.raises(DatasetError, match=r"notes\.txt exists and is a file, not a dataset folder"):
        DatasetWriter(notes, ATTRS)
    with pytest.raises(DatasetError, match=r"notes\.txt/data/garden cannot be created: .*notes\.txt is a file"):
        DatasetWriter(notes / "data" / "garden", ATTRS)
    other = tmp_path / "bundle"
    other.mkdir()
    (other / "config.toml").write_text("")
    with pytest.raises(DatasetError, match=r"bundle is a folder but not a scaleframe dataset"):
        DatasetWriter(other, ATTRS)
    assert notes.read_text() == "keep me" and sorted(os.listdir(tmp_path)) == ["bundle", "notes.txt"]
    assert os.listdir(other) == ["config.toml"]


def test_bad_paths_and_files_are_one_line_errors(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    with pytest.raises(DatasetError, match=r"notes\.h5 is not an HDF5 file"):
        OfflineDataset.open(text)
    with pytest.raises(DatasetError, match=r"missing does not exist"):
        OfflineDataset.open(tmp_path / "missing")
    with pytest.raises(DatasetError, match=r"empty holds no complete trajectory"):
        (tmp_path / "empty").mkdir()
        OfflineDataset.open(tmp_path / "empty")

    good = tmp_path / "good"
    write(good, [30, 30], size=16)
    with pytest.raises(DatasetError, match=r"holds 16x16 images but the config expects 64x64"):
        OfflineDataset.open(good, image_size=64)

    # a disk fault (a kill cannot do this: files only appear by a rename) names the file
    traj = good / "traj_00001.h5"
    data = traj.read_bytes()
    traj.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"traj_00001\.h5 cannot be read, it may be truncated") as err:
        OfflineDataset.open(good)
    assert "\n" not in str(err.value) and "move it out of" in str(err.value)

    traj.write_bytes(data)
    with h5py.File(traj, "a") as f:
        del f["odom"]
    with pytest.raises(DatasetError, match=r"traj_00001 has no 'odom' array"):
        OfflineDataset.open(good)

    (good / "attrs.json").write_text('{"scenario": "garden"}')
    with pytest.raises(DatasetError, match="not a scaleframe dataset: attribute"):
        OfflineDataset.open(good)
    (good / "attrs.json").unlink()
    with pytest.raises(DatasetError, match="is a folder but not a scaleframe dataset"):
        OfflineDataset.open(good)

    bare = tmp_path / "bare.h5"
    with h5py.File(bare, "w") as f:
        f.create_group("traj_00000")
    with pytest.raises(DatasetError, match="not a scaleframe dataset"):
        OfflineDataset.open(bare)


def test_writing_and_reading_a_dataset_does_not_import_torch():
    code = ("import sys, scaleframe.data, scaleframe.data.writer, scaleframe.data.reader; "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


# -- SIGKILL at random instants -------------------------------------------------------------------

WRITER_LOOP = """
import sys, time
sys.path.insert(0, {tests!r})
from data_fixtures import ATTRS, make_noisy_trajectory
from scaleframe.data import DatasetWriter
w = DatasetWriter({path!r}, {{**ATTRS, "image_size": [16, 16]}})
have = w.indices()
print("ready", flush=True)
for i in range(int(sys.argv[1])):
    if i not in have:
        w.write(make_noisy_trajectory(i))
        print(i, flush=True)  # after write returned: trajectory i must survive whatever comes next
if sys.argv[2] == "wait":  # for the kill, however fast the writing went
    time.sleep(600)
w.close()
"""
PER_WRITER = 8  # trajectories one writer may add before the kill: bounds the test's work

KILLS = 30


@pytest.mark.slow
def test_every_reported_trajectory_survives_sigkill_at_random_instants(tmp_path):
    path = tmp_path / "garden"
    script = WRITER_LOOP.format(tests=str(Path(__file__).parent), path=str(path))
    rng = np.random.default_rng(30)
    # most kills come a random time after the writer is ready (mid-write, mid-rename, mid-fsync);
    # every fifth a random time after the start (mid-import, mid-open, mid-cleanup of leftovers)
    schedule = [("spawn", float(rng.uniform(0.0, 0.8))) if k % 5 == 4 else ("ready", float(rng.uniform(0.0, 0.05)))
                for k in range(KILLS)]
    expected: dict[int, Trajectory] = {}  # what each trajectory read so far must hold
    reported: set[int] = set()
    cut_short = 0
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])  # a neighbour on the CPU
    started = time.monotonic()
    try:
        for k, (since, delay) in enumerate(schedule):
            until = len(expected) + PER_WRITER
            proc = subprocess.Popen([sys.executable, "-c", script, str(until), "wait"],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            assert proc.stdout is not None
            if since == "ready":
                line = proc.stdout.readline()
                assert line == "ready\n", f"kill {k}: the writer did not reopen the dataset: " \
                                          f"{proc.communicate()[1][-2000:]}"
            time.sleep(delay)
            assert proc.poll() is None, f"kill {k}: the writer ended by itself: {proc.communicate()[1][-2000:]}"
            os.kill(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            now = {int(s) for s in out.split() if s.isdigit()}
            reported |= now
            names = os.listdir(path) if path.exists() else []
            cut_short += any(n.endswith(".partial") for n in names)
            if not any(n.startswith("traj_") for n in names):  # killed before its first trajectory
                assert not reported
                with pytest.raises(DatasetError):
                    OfflineDataset.open(path)
                continue
            ds = OfflineDataset.open(path, image_size=16)
            present = [int(t.name[len("traj_"):]) for t in ds.trajectories]
            assert present == list(range(len(present))), f"kill {k}: a gap in {present}"
            assert reported <= set(present), f"kill {k}: lost {sorted(reported - set(present))}"
            # this writer's new trajectories: those it reported, and perhaps one renamed but not reported
            assert len(set(present) - set(expected) - now) <= 1, f"kill {k}: {present} after {sorted(now)}"
            for i in present:
                expected.setdefault(i, make_noisy_trajectory(i))
            want = [expected[i] for i in present]
            np.testing.assert_array_equal(ds.rgb, np.concatenate([t.rgb for t in want]))
            np.testing.assert_array_equal(ds.actions, np.concatenate([t.action for t in want]))
            np.testing.assert_array_equal(ds.collisions, np.concatenate([t.collision for t in want]))
            np.testing.assert_array_equal(ds.odom, np.concatenate([t.odom for t in want]))
            np.testing.assert_array_equal(ds.times, np.concatenate([t.time for t in want]))
            assert [t.lighting for t in ds.trajectories] == [t.lighting for t in want]

        # and writing resumes: a last writer, left to finish, completes the dataset and tidies it
        until = len(expected) + 3
        done = subprocess.run([sys.executable, "-c", script, str(until), "exit"], capture_output=True,
                              text=True, timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
    finally:
        busy.kill()
        busy.wait()
    ds = OfflineDataset.open(path, image_size=16)
    assert [t.name for t in ds.trajectories] == [f"traj_{i:05d}" for i in range(until)]
    assert not [n for n in os.listdir(path) if n.endswith(".partial")] and ds.interrupted == []
    want = [expected.get(i) or make_noisy_trajectory(i) for i in range(until)]
    np.testing.assert_array_equal(ds.rgb, np.concatenate([t.rgb for t in want]))
    np.testing.assert_array_equal(ds.load_gt_pose(), np.concatenate([t.gt_pose for t in want]))
    print(f"{KILLS} kills in {time.monotonic() - started:.1f} s, {len(reported)} trajectories reported, "
          f"{cut_short} kills left a partial file")
