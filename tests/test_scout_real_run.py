"""``scaleframe run --world scout-real``: the same deployment loop on the real-robot adapter, here
against the simulated base on a virtual CAN bus and a video file as the camera."""

from __future__ import annotations

import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from data_fixtures import ATTRS, make_trajectory
from scout_base_sim import ScoutBaseSim, unique_channel

from scaleframe.cli import main
from scaleframe.data import DatasetWriter

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bundle_and_map(tmp_path_factory):
    root = tmp_path_factory.mktemp("real")
    data, bundle, tmap = root / "d", root / "bundle", root / "map.h5"
    with DatasetWriter(data, {**ATTRS, "scenario": "scout-real", "image_size": [64, 64]}) as w:
        for i in range(3):
            w.write(make_trajectory(i, 30, 64))
    # the loop, not the model, is under test: a bundle trained for a step or two will do
    for args in (["train", "--dataset", str(data), "--out", str(bundle), "--preset", "quick", "--quiet",
                  "--set", "train.stage1_steps=2", "--set", "train.stage2_steps=2", "--set", "novelty.steps=2"],
                 ["map", "--dataset", str(data), "--bundle", str(bundle), "--out", str(tmap)]):
        proc = subprocess.run([sys.executable, "-m", "scaleframe.cli", *args], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-2000:]
    return root, bundle, tmap


def test_run_drives_the_real_adapter_and_leaves_the_robot_stopped(bundle_and_map, request, capsys):
    root, bundle, tmap = bundle_and_map
    video = root / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (160, 120))
    for k in range(40):
        writer.write(np.full((120, 160, 3), 40 + 4 * k, np.uint8))
    writer.release()
    goal = root / "goal.png"
    cv2.imwrite(str(goal), np.full((64, 64, 3), 120, np.uint8))
    with ScoutBaseSim(unique_channel(request.node.name)) as base:
        code = main(["run", "--world", "scout-real", "--set", f"world.can_channel={base.channel}",
                     "--set", "world.can_interface=virtual", "--set", f"world.camera={video}",
                     "--set", "world.connect_timeout_s=0.5", "--bundle", str(bundle), "--map", str(tmap),
                     "--goal-image", str(goal), "--max-steps", "6", "--out", str(root / "run.json"),
                     "--set", "navigation.v_arrive=1e9"])  # an untrained bundle must not "arrive" at once
        time.sleep(0.1)
        commands = base.motion_commands()
    out = capsys.readouterr().out
    assert code in (0, 1) and "outcome:" in out and "scale in scout-real" in out
    assert len(commands) > 10  # the 50 Hz sender ran during the trial
    assert commands[-1][1:] == (0.0, 0.0)  # and the robot was left stopped
    run = __import__("json").loads((root / "run.json").read_text())
    assert run["outcome"]["steps"] == 6 and run["outcome"]["reason"] == "time_limit"
    assert all(step["pose"] is None for step in run["steps"])  # no ground truth on a robot


def test_run_without_a_goal_image_or_with_a_missing_camera_is_one_line_error(bundle_and_map, request, capsys):
    root, bundle, tmap = bundle_and_map
    video = root / "camera.avi"  # written by the test above
    for camera, needle in ((str(video), "--goal-image"), ("missing.avi", "missing.avi")):
        with ScoutBaseSim(unique_channel(request.node.name + needle)) as base:
            code = main(["run", "--world", "scout-real", "--set", f"world.can_channel={base.channel}",
                         "--set", "world.can_interface=virtual", "--set", f"world.camera={camera}",
                         "--set", "world.connect_timeout_s=0.5", "--bundle", str(bundle), "--map", str(tmap)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and needle in err[0], (code, err)  # bad inputs exit 2
