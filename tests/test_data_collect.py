"""Collection: long recordings written in chunks, their continuity across chunks and collisions,
resume after a real kill, the same seed giving the same data, and extending a collection."""

from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from data_fixtures import ATTRS, make_trajectory, write_single_file

from scaleframe.data import OfflineDataset
from scaleframe.data.collect import (
    CollectConfig,
    collect,
    collection_world,
    drive_recording,
    plan_chunk,
    plan_recordings,
)
from scaleframe.data.format import DatasetError
from scaleframe.data.writer import DatasetWriter

SMALL = ["--world", "garden", "--set", "world.scale=0.2", "--minutes", "2",
         "--set", "collect.trajectory_seconds=[8.0, 16.0]", "--set", "collect.collision_share=0.25"]
#: a small world for direct calls: the small garden, tiny frames, no pedestrians
WORLD = {"scale": 0.2, "image_size": 16, "pedestrians": 0}
CHUNKY = CollectConfig(minutes=2, trajectory_seconds=(8.0, 16.0), collision_share=0.3)
LONGER = CHUNKY.model_copy(update={"minutes": 3.0})


def scaleframe(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-m", "scaleframe.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


@pytest.fixture(scope="module")
def small_world():
    return collection_world("garden", WORLD, "seed = 0\n")


@pytest.fixture(scope="module")
def env():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    world = ScoutMiniEnv("garden", **WORLD)
    yield world
    world.close()


@pytest.fixture(scope="module")
def recording(env):
    """Recording 0 of the small garden, driven once: its chunks in order."""
    plan = plan_recordings(LONGER, 0, env.data_lighting)[0]
    return list(drive_recording(env, plan, LONGER, 0))


def files(path) -> dict[str, tuple[dict, dict]]:
    """Every trajectory file of a dataset folder: (attributes, arrays), by name."""
    out = {}
    for name in sorted(os.listdir(path)):
        if name.endswith(".h5"):
            with h5py.File(path / name, "r") as f:
                out[name] = ({k: np.asarray(v).tolist() for k, v in f.attrs.items()},
                             {k: f[k][()] for k in f})
    return out


def assert_same_files(a, b) -> None:
    fa, fb = files(a), files(b)
    assert list(fa) == list(fb)
    for name in fa:
        assert fa[name][0] == fb[name][0], name
        for key, value in fa[name][1].items():
            np.testing.assert_array_equal(value, fb[name][1][key], err_msg=f"{name}/{key}")


# -- the plan ------------------------------------------------------------------------------------


def test_one_recording_per_lighting_and_chunks_fixed_by_the_seed_whatever_the_minutes():
    lighting = ("morning", "afternoon")
    ten, fifty = CollectConfig(minutes=10), CollectConfig(minutes=50)
    short, long = plan_recordings(ten, 3, lighting), plan_recordings(fifty, 3, lighting)
    assert [p.lighting for p in short] == ["morning", "afternoon"] and [p.seconds for p in short] == [300.0, 300.0]
    assert [p.seed for p in short] == [p.seed for p in long] and [p.seconds for p in long] == [1500.0, 1500.0]
    assert short[0].seed != short[1].seed
    for r in (0, 1):
        for c in range(30):
            a, b = plan_chunk(ten, 3, short[r], c), plan_chunk(fifty, 3, long[r], c)
            assert a == b and a.index == 2 * c + r and a.recording == r and a.chunk == c
            assert 40.0 <= a.duration_s <= 110.0
            assert (a.crash_after_s is not None) == a.collide
            if a.collide:
                assert 0.3 * a.duration_s <= a.crash_after_s <= 0.7 * a.duration_s
    chunks = [plan_chunk(CollectConfig(collision_share=0.1), 3, short[c % 2], c // 2) for c in range(400)]
    assert sum(c.collide for c in chunks) in (39, 40, 41)  # the share in every prefix, to within one
    assert plan_chunk(CollectConfig(), 4, short[0], 0) != plan_chunk(CollectConfig(), 3, short[0], 0)


# -- one recording -----------------------------------------------------------------------------


def test_the_chunks_of_a_recording_run_on_in_odometry_and_ground_truth(recording, env):
    dt = 1.0 / env.control_rate_hz
    assert [t.attrs["recording_chunk"] for t in recording] == list(range(len(recording)))
    assert {t.attrs["recording"] for t in recording} == {0} and recording[0].attrs["continues"] is False
    assert [t.index for t in recording] == [2 * c for c in range(len(recording))]
    joined = 0
    for before, after in zip(recording[:-1], recording[1:], strict=True):
        assert after.attrs["continues"] == (not before.collision[-1])
        assert np.all(np.diff(after.time) == pytest.approx(dt)) and after.time[0] == 0.0
        if not after.attrs["continues"]:
            continue
        joined += 1
        # one control step from the last frame of one chunk to the first of the next, as inside a chunk
        step_gt = np.hypot(*(after.gt_pose[0, :2] - before.gt_pose[-1, :2]))
        step_odom = np.hypot(*(after.odom[0, :2] - before.odom[-1, :2]))
        assert step_gt == pytest.approx(abs(before.action[-1, 0]) * dt, abs=0.03)
        assert step_odom == pytest.approx(step_gt, abs=0.01)  # the odometry was not reset
        turn = (after.gt_pose[0, 2] - before.gt_pose[-1, 2] + np.pi) % (2 * np.pi) - np.pi
        odom_turn = (after.odom[0, 2] - before.odom[-1, 2] + np.pi) % (2 * np.pi) - np.pi
        assert odom_turn == pytest.approx(turn, abs=0.02)
    assert joined >= 3
    # the odometry integrates the whole drive: it starts at zero once, at the start of the recording
    assert np.allclose(recording[0].odom[0], 0.0) and not np.allclose(recording[-1].odom[0], 0.0)
    moved = sum(np.hypot(*np.diff(t.gt_pose[:, :2], axis=0).T).sum() for t in recording)
    assert moved > 40.0  # it drives, it does not stand


def test_a_collision_ends_its_chunk_and_the_drive_goes_on_from_where_it_hit(recording):
    crashes = [i for i, t in enumerate(recording) if t.collision[-1]]
    assert crashes and any(recording[i].attrs["planned_collision"] for i in crashes)
    assert crashes[0] + 1 < len(recording)  # the drive goes on after it
    for i in crashes:
        hit, after = recording[i], recording[i + 1] if i + 1 < len(recording) else None
        assert hit.collision.sum() == 1  # the collision frame is the chunk's last
        if after is None:
            continue
        assert after.attrs["continues"] is False and after.attrs["recording"] == hit.attrs["recording"]
        # not teleported: it starts a step or two of backing away from the crash, odometry running on
        assert np.hypot(*(after.gt_pose[0, :2] - hit.gt_pose[-1, :2])) < 2.0
        assert np.hypot(*(after.odom[0, :2] - hit.odom[-1, :2])) < 2.0
        assert not after.collision[:5].any()
        assert after.action[:3, 0].max() < 0  # it backs away from what it drove into ...
        away = np.hypot(*(after.gt_pose[:, :2] - hit.gt_pose[-1, :2]).T)
        assert away.max() > 1.0  # ... and drives on
    for t in recording:
        if t.attrs["planned_collision"]:
            assert t.collision[-1], t.index


def test_re_driving_without_the_camera_reaches_the_same_chunks(env, recording):
    plan = plan_recordings(LONGER, 0, env.data_lighting)[0]
    have = {t.index: t.length for t in recording[:5]}  # up to the crash and its back-off
    again = list(drive_recording(env, plan, LONGER, 0, have))
    assert [t.index for t in again] == [t.index for t in recording[5:]]
    for a, b in zip(again, recording[5:], strict=True):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.odom, b.odom)
        np.testing.assert_array_equal(a.gt_pose, b.gt_pose)
        assert a.attrs == b.attrs
    assert env.render_frames  # rendering is back on afterwards
    wrong = {**have, recording[1].index: recording[1].length + 1}
    with pytest.raises(DatasetError, match="traj_00002 holds"):
        list(drive_recording(env, plan, LONGER, 0, wrong))


# -- whole collections ---------------------------------------------------------------------------


@pytest.mark.slow
def test_a_collection_records_each_lighting_continuously_and_extends_without_changing(small_world, tmp_path):
    one = CollectConfig(minutes=1, trajectory_seconds=(8.0, 16.0), collision_share=0.3)
    counts = collect(small_world, tmp_path / "a", one, seed=0)
    assert counts["recordings"] == 2 and counts["written"] == counts["planned"] >= 4
    first = {name: (os.stat(tmp_path / "a" / name).st_mtime_ns, (tmp_path / "a" / name).read_bytes())
             for name in os.listdir(tmp_path / "a") if name.endswith(".h5")}
    data = OfflineDataset.open(tmp_path / "a")
    assert set(data.traj_recording.tolist()) == {0, 1}
    assert {t.lighting for t, r in zip(data.trajectories, data.traj_recording, strict=True) if r == 0} == {"morning"}
    for r in (0, 1):
        frames = data.traj_length[data.traj_recording == r].sum()
        assert frames >= 30 * data.rate_hz  # each its share of the minute
        assert sorted(data.traj_chunk[data.traj_recording == r]) == list(range(int((data.traj_recording == r).sum())))

    more = one.model_copy(update={"minutes": 2.0})
    counts = collect(small_world, tmp_path / "a", more, seed=0)
    assert counts["already_there"] == len(first) and counts["written"] > 0
    for name, (mtime, content) in first.items():  # what was there is untouched
        assert os.stat(tmp_path / "a" / name).st_mtime_ns == mtime and (tmp_path / "a" / name).read_bytes() == content
    collect(small_world, tmp_path / "b", more, seed=0)
    assert_same_files(tmp_path / "a", tmp_path / "b")  # the same as two minutes collected at once


def test_a_resumed_collection_writes_only_the_missing_chunks_and_the_same_files(small_world, tmp_path):
    full, cut = tmp_path / "full", tmp_path / "cut"
    collect(small_world, full, CHUNKY, seed=0)
    shutil.copytree(full, cut)
    names = sorted(n for n in os.listdir(cut) if n.endswith(".h5"))
    gone = [names[2], names[5], names[-1]]  # chunks inside recordings and at their ends
    for name in gone:
        (cut / name).unlink()
    counts = collect(small_world, cut, CHUNKY, seed=0)
    assert counts["written"] == len(gone) and counts["already_there"] == len(names) - len(gone)
    assert_same_files(full, cut)
    assert collect(small_world, cut, CHUNKY, seed=0)["written"] == 0  # complete: nothing driven
    with pytest.raises(DatasetError, match="--seed 0, not 1"):
        collect(small_world, cut, CHUNKY, seed=1)


@pytest.mark.slow
def test_the_same_seed_gives_the_same_dataset_with_one_and_two_workers(small_world, tmp_path):
    collect(small_world, tmp_path / "one", CHUNKY, seed=0)
    collect(small_world, tmp_path / "two", CHUNKY.model_copy(update={"workers": 2}), seed=0)
    assert_same_files(tmp_path / "one", tmp_path / "two")


def test_a_collection_of_trajectories_driven_one_by_one_is_kept_or_refused(small_world, tmp_path):
    old = tmp_path / "old"
    with DatasetWriter(old, small_world.attrs) as writer:
        for i in range(3):
            writer.write(make_trajectory(i, 100, size=16))
    assert collect(small_world, old, CollectConfig(minutes=0.9), seed=0)["written"] == 0  # finished: as it is
    with pytest.raises(DatasetError, match="trajectories driven one by one"):
        collect(small_world, old, CollectConfig(minutes=2), seed=0)
    assert sorted(os.listdir(old)) == ["attrs.json", "traj_00000.h5", "traj_00001.h5", "traj_00002.h5"]


@pytest.mark.slow
def test_collect_killed_halfway_resumes_with_every_trajectory_once(tmp_path):
    killed, reference = tmp_path / "killed", tmp_path / "reference"
    proc = scaleframe("collect", *SMALL, "--out", str(killed))
    assert proc.stderr is not None
    seen, deadline = b"", time.time() + 120
    while b"trajectory 3/" not in seen and time.time() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stderr], [], [], 0.05)
        if ready:
            seen += os.read(proc.stderr.fileno(), 4096)
    assert proc.poll() is None, "the collection ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = OfflineDataset.open(killed)
    info = subprocess.run([sys.executable, "-m", "scaleframe.cli", "data", "info", str(killed), "--json"],
                          capture_output=True, text=True, check=True)  # what the kill left: all readable
    assert f'"trajectories": {len(partial.trajectories)}' in info.stdout

    out, err = scaleframe("collect", *SMALL, "--out", str(killed), "--quiet").communicate(timeout=300)
    assert "were already there" in out, err
    out, err = scaleframe("collect", *SMALL, "--out", str(reference), "--workers", "2", "--quiet"
                          ).communicate(timeout=300)
    assert "trajectories written" in out and "in 2 recording(s)" in out, err

    a, b = OfflineDataset.open(killed), OfflineDataset.open(reference)
    assert 3 <= len(partial.trajectories) < len(b.trajectories)
    names = [t.name for t in a.trajectories]
    assert names == [f"traj_{i:05d}" for i in range(len(names))] == [t.name for t in b.trajectories]
    np.testing.assert_array_equal(a.rgb, b.rgb)  # same seed, same data, whatever the workers
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.collisions, b.collisions)
    np.testing.assert_array_equal(a.odom, b.odom)
    np.testing.assert_array_equal(a.traj_continues, b.traj_continues)
    assert a.collisions.any()
    assert sorted(os.listdir(killed)) == ["attrs.json", *[f"{n}.h5" for n in names]]  # no leftover

    info = subprocess.run([sys.executable, "-m", "scaleframe.cli", "data", "info", str(killed), "--json"],
                          capture_output=True, text=True, check=True)
    assert f'"trajectories": {len(names)}' in info.stdout and '"recordings": 2' in info.stdout


def test_bad_collect_inputs_are_one_line_errors(tmp_path, capsys):
    from scaleframe.cli import main

    not_h5 = tmp_path / "notes.h5"
    not_h5.write_text("keep me")
    small = ["collect", "--world", "garden", "--set", "world.scale=0.2", "--quiet"]
    assert main([*small, "--out", str(not_h5)]) == 2
    assert not_h5.read_text() == "keep me"  # nothing written before is lost
    assert main([*small, "--out", str(not_h5 / "garden")]) == 2
    old = tmp_path / "old.h5"
    write_single_file(old, [make_trajectory(0, 4)])
    before = old.read_bytes()
    assert main([*small, "--out", str(old)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "notes.h5 exists and is a file" in err[0] and "notes.h5 is a file, not a folder" in err[1]
    assert len(err) == 3 and f"scaleframe data convert {old} {tmp_path / 'old'}" in err[2]
    assert old.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["notes.h5", "old.h5"]
    assert main(["collect", "--world", "garden", "--minutes", "-1", "--out", str(tmp_path / "x")]) == 2


# -- reading recordings back ---------------------------------------------------------------------


def test_a_dataset_written_before_recordings_loads_with_a_recording_per_trajectory(tmp_path):
    with DatasetWriter(tmp_path / "old", ATTRS) as writer:
        for i in range(3):
            writer.write(make_trajectory(i, 5))
    data = OfflineDataset.open(tmp_path / "old")
    assert data.traj_recording.dtype == np.int64 and data.traj_continues.dtype == bool
    assert len(set(data.traj_recording.tolist())) == 3 and not data.traj_continues.any()
    assert data.traj_chunk.tolist() == [0, 0, 0]
    single = tmp_path / "old.h5"
    write_single_file(single, [make_trajectory(0, 4), make_trajectory(1, 4)])
    assert len(set(OfflineDataset.open(single).traj_recording.tolist())) == 2


def test_recordings_are_read_back_kept_by_subsets_and_given_in_memory(tmp_path):
    with DatasetWriter(tmp_path / "d", ATTRS) as writer:
        for i, (r, c, cont) in enumerate([(0, 0, False), (1, 0, False), (0, 1, True), (1, 1, True), (0, 2, False)]):
            traj = make_trajectory(i, 5)
            traj.attrs = {"recording": r, "recording_chunk": c, "continues": cont}
            writer.write(traj)
        loose = make_trajectory(5, 5)  # one from before recordings: a recording of its own
        writer.write(loose)
    data = OfflineDataset.open(tmp_path / "d")
    assert data.traj_recording.tolist() == [0, 1, 0, 1, 0, 2]
    assert data.traj_chunk.tolist() == [0, 0, 1, 1, 2, 0]
    assert data.traj_continues.tolist() == [False, False, True, True, False, False]
    assert data.trajectories[2].attrs["recording_chunk"] == 1
    sub = data.subset([5, 2, 3, 1])
    assert sub.traj_recording.tolist() == [2, 0, 1, 1]
    # chunk 1 of recording 0 continues from chunk 0, which the subset left out
    assert sub.traj_continues.tolist() == [False, False, True, False]
    assert sub.subset([2]).traj_continues.tolist() == [False]

    memory = OfflineDataset.from_arrays(np.zeros((9, 4, 4, 3), np.uint8), [3, 3, 3], np.zeros((9, 2), np.float32),
                                        np.zeros(9, bool), np.zeros((9, 3), np.float32), ["morning"] * 3,
                                        recordings=[4, 4, 7], continues=[False, True, True])
    assert memory.traj_recording.tolist() == [4, 4, 7] and memory.traj_chunk.tolist() == [0, 1, 0]
    assert memory.traj_continues.tolist() == [False, True, False]  # recording 7's first chunk continues nothing
    plain = OfflineDataset.from_arrays(np.zeros((6, 4, 4, 3), np.uint8), [3, 3], np.zeros((6, 2), np.float32),
                                       np.zeros(6, bool), np.zeros((6, 3), np.float32), ["morning"] * 2)
    assert plain.traj_recording.tolist() == [0, 1] and not plain.traj_continues.any()
    with pytest.raises(ValueError, match="recordings has 1 entries for 2 trajectories"):
        OfflineDataset.from_arrays(np.zeros((6, 4, 4, 3), np.uint8), [3, 3], np.zeros((6, 2), np.float32),
                                   np.zeros(6, bool), np.zeros((6, 3), np.float32), ["morning"] * 2, recordings=[0])
