"""Collection: the behaviour policy, resume after a real kill, and the same seed giving the same data."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from data_fixtures import make_trajectory, write_single_file
from scaleframe_worlds.mujoco_scout.config import DATA_LIGHTING

from scaleframe.data import OfflineDataset
from scaleframe.data.collect import CollectConfig, drive_trajectory, plan_collection

SMALL = ["--world", "garden", "--set", "world.scale=0.2", "--minutes", "2",
         "--set", "collect.trajectory_seconds=[8.0, 16.0]", "--set", "collect.collision_share=0.25"]


def scaleframe(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-m", "scaleframe.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def test_plan_is_fixed_by_the_seed_and_extends_without_changing():
    a = plan_collection(CollectConfig(minutes=10), seed=3, lighting=DATA_LIGHTING)
    b = plan_collection(CollectConfig(minutes=20), seed=3, lighting=DATA_LIGHTING)
    assert b[: len(a)] == a and len(b) > len(a)
    assert [p.lighting for p in a[:4]] == ["morning", "afternoon", "morning", "afternoon"]
    long = plan_collection(CollectConfig(minutes=300, collision_share=0.1), seed=3,
                           lighting=DATA_LIGHTING)
    assert abs(sum(p.collide for p in long) / len(long) - 0.1) < 0.02
    assert plan_collection(CollectConfig(minutes=10), seed=4, lighting=DATA_LIGHTING) != a


@pytest.mark.slow
def test_behaviour_policy_collides_only_when_planned():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    env = ScoutMiniEnv("garden", scale=0.2)
    config = CollectConfig(minutes=1.5, trajectory_seconds=(20.0, 30.0), collision_share=0.5)
    plans = plan_collection(config, seed=0, lighting=env.data_lighting)
    assert any(p.collide for p in plans) and not all(p.collide for p in plans)
    for plan in plans:
        traj = drive_trajectory(env, plan)
        assert bool(traj.collision.any()) == plan.collide, plan
        moved = np.linalg.norm(np.diff(traj.gt_pose[:, :2], axis=0), axis=1).sum()
        assert moved > 5.0  # it drives, it does not stand
        assert (np.abs(traj.action[:, 0]) <= env.v_max).all()
    env.close()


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
    assert 3 <= len(partial.trajectories) < len(plan_collection(CollectConfig(minutes=2, trajectory_seconds=(
        8.0, 16.0)), 0, DATA_LIGHTING))
    info = subprocess.run([sys.executable, "-m", "scaleframe.cli", "data", "info", str(killed), "--json"],
                          capture_output=True, text=True, check=True)  # what the kill left: all readable
    assert f'"trajectories": {len(partial.trajectories)}' in info.stdout

    out, err = scaleframe("collect", *SMALL, "--out", str(killed), "--quiet").communicate(timeout=300)
    assert "were already there" in out, err
    out, err = scaleframe("collect", *SMALL, "--out", str(reference), "--workers", "2", "--quiet"
                          ).communicate(timeout=300)
    assert "trajectories written" in out, err

    a, b = OfflineDataset.open(killed), OfflineDataset.open(reference)
    names = [t.name for t in a.trajectories]
    assert names == [f"traj_{i:05d}" for i in range(len(names))] == [t.name for t in b.trajectories]
    np.testing.assert_array_equal(a.rgb, b.rgb)  # same seed, same data, whatever the workers
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.collisions, b.collisions)
    assert a.collisions.any()
    assert sorted(os.listdir(killed)) == ["attrs.json", *[f"{n}.h5" for n in names]]  # no leftover

    info = subprocess.run([sys.executable, "-m", "scaleframe.cli", "data", "info", str(killed), "--json"],
                          capture_output=True, text=True, check=True)
    assert f'"trajectories": {len(names)}' in info.stdout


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
