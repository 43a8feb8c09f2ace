"""Keyboard teleoperation of scout-real: the key state machine, the recorder, and whole sessions
on the simulated base (virtual CAN) with a video file as the camera, driven by scripted keys."""

import io
from datetime import datetime

import numpy as np
import pytest
from scaleframe_worlds.scout_real.config import ScoutRealConfig
from scaleframe_worlds.scout_real.plugin import build_world
from scaleframe_worlds.scout_real.teleop import (
    Event,
    ScriptedKeys,
    TeleopState,
    TerminalKeys,
    TrajectoryRecorder,
    default_lighting,
    parse_keys,
)
from scout_base_sim import ScoutBaseSim, unique_channel
from test_scout_real_world import write_video
from toy_components import ToyPlugin

from scaleframe.cli import build_parser, main
from scaleframe.commands.collect_cmd import run_collect
from scaleframe.data.reader import OfflineDataset
from scaleframe.data.writer import DatasetWriter
from scaleframe.errors import ConfigError
from scaleframe.plugins import load_plugins


def state(**kw):
    return TeleopState(1.0, 1.0, linear_steps=10, angular_steps=5, **kw)


# -- the key state machine ---------------------------------------------------------------------


def test_w_and_s_step_the_speed_and_clamp_at_the_configured_maximum():
    s = state()
    assert s.handle("w").linear == pytest.approx(0.1)
    for _ in range(3):
        s.handle("up")  # the arrow does what w does
    assert s.linear == pytest.approx(0.4)
    for _ in range(20):
        s.handle("w")
    assert s.linear == 1.0
    for _ in range(30):
        s.handle("s")
    assert s.linear == -1.0  # reverse, clamped the same way
    for _ in range(10):
        s.handle("down" if _ % 2 else "w")
    assert s.linear == -1.0  # five up, five down


def test_a_and_d_step_the_turn_rate_and_return_exactly_to_straight():
    s = state()
    s.handle("a")
    s.handle("left")
    assert s.angular == pytest.approx(0.4)  # left is positive w
    for _ in range(9):
        s.handle("a")
    assert s.angular == 1.0
    for _ in range(5):
        s.handle("d")
    assert s.angular == 0.0
    assert s.handle("right").angular == pytest.approx(-0.2)


def test_space_stops_and_unknown_keys_change_nothing():
    s = state()
    s.handle("w"), s.handle("a")
    assert s.handle("x") == s.command() and (s.linear, s.angular) != (0.0, 0.0)
    cmd = s.handle(" ")
    assert (cmd.linear, cmd.angular, cmd.event) == (0.0, 0.0, Event.NONE)


def test_r_toggles_recording_and_ending_a_trajectory_stops_the_robot():
    s = state()
    s.handle("w")
    assert s.handle("r").event is Event.START_RECORDING and s.linear == pytest.approx(0.1)
    cmd = s.handle("r")
    assert (cmd.event, cmd.linear, s.recording) == (Event.STOP_RECORDING, 0.0, False)


def test_c_ends_a_recording_in_a_collision_and_always_stops():
    s = state()
    s.handle("w")
    assert s.handle("c") == s.command(Event.NONE) and s.linear == 0.0  # not recording: just stop
    s.handle("r"), s.handle("w")
    cmd = s.handle("c")
    assert (cmd.event, cmd.linear, s.recording) == (Event.COLLISION, 0.0, False)


def test_q_quits_with_zero_velocity_and_stays_quit():
    s = state()
    s.handle("w"), s.handle("d")
    cmd = s.handle("q")
    assert (cmd.linear, cmd.angular, cmd.event, s.quit) == (0.0, 0.0, Event.QUIT, True)
    assert s.handle("w") == s.command(Event.QUIT) and s.linear == 0.0


def test_l_toggles_the_lighting_label_and_the_default_follows_the_time_of_day():
    s = state(lighting="afternoon")
    assert s.handle("l").event is Event.LIGHTING and s.lighting == "morning"
    assert s.handle("l") and s.lighting == "afternoon"
    assert default_lighting(datetime(2024, 5, 1, 9, 30)) == "morning"
    assert default_lighting(datetime(2024, 5, 1, 15, 0)) == "afternoon"
    with pytest.raises(ConfigError, match="collect.lighting = 'dusk'"):
        state(lighting="dusk")


def test_terminal_bytes_become_key_names_arrows_included():
    assert parse_keys(b"w\x1b[Aa\x1b[D \x1b[B\x1b[C") == ["w", "up", "a", "left", " ", "down", "right"]
    assert parse_keys(b"\x1b[15~q\x1bOA") == ["q", "up"]  # F5 is dropped


def test_stdin_that_is_not_a_terminal_is_a_one_line_error():
    with pytest.raises(ConfigError, match="--teleop needs an interactive terminal"):
        TerminalKeys(io.StringIO("wwq"))


# -- the recorder ------------------------------------------------------------------------------


def obs_at(k):
    return {"rgb": np.full((64, 64, 3), k, np.uint8), "odom": np.array([0.1 * k, 0.0, 0.0], np.float32)}


def test_the_recorder_makes_a_whole_trajectory_with_nan_ground_truth(tmp_path):
    rec = TrajectoryRecorder(next_index=7)
    assert rec.start("afternoon") == 7
    for k in range(4):
        rec.add(obs_at(k), (0.1 * k, -0.2), stamp=100.0 + 0.2 * k, battery_voltage=26.0 - 0.1 * k)
    traj = rec.stop("collision", collision=True)
    assert (traj.index, traj.length, traj.lighting, rec.next_index, rec.recording) == \
        (7, 4, "afternoon", 8, False)
    assert traj.rgb.dtype == np.uint8 and traj.rgb.shape == (4, 64, 64, 3)
    assert traj.odom.dtype == np.float32 and traj.action.dtype == np.float32
    assert traj.collision.tolist() == [False, False, False, True]
    assert np.allclose(traj.time, [0.0, 0.2, 0.4, 0.6]) and traj.time.dtype == np.float64
    assert np.allclose(traj.action[:, 0], [0.0, 0.1, 0.2, 0.3])
    assert traj.gt_pose.shape == (4, 3) and np.isnan(traj.gt_pose).all()
    assert traj.attrs["ground_truth"] is False and traj.attrs["ended_by"] == "collision"

    attrs = {"scenario": "scout-real", "world_seed": 0, "rate_hz": 5.0, "image_size": [64, 64],
             "camera_fov_deg": 69.0, "v_max": 1.0, "w_max": 1.0, "ground_truth": False}
    with DatasetWriter(tmp_path / "real", attrs) as writer:
        writer.write(traj)
    data = OfflineDataset.open(tmp_path / "real", image_size=64)
    assert data.num_frames == 4 and data.collisions.tolist() == [False, False, False, True]
    assert data.trajectories[0].lighting == "afternoon" and data.attrs["ground_truth"] == 0
    assert np.isnan(data.load_gt_pose()).all()


def test_the_recorders_trajectories_are_the_chunks_of_one_recording():
    rec = TrajectoryRecorder(next_index=4, recording=2)
    chunks = []
    for first, last in ((10, 13), (14, 16), (20, 22), (23, 23), (24, 25)):  # steps of each recording
        rec.start("morning")
        for step in range(first, last + 1):
            rec.add(obs_at(step), (0.1, 0.0), stamp=step * 0.2, step=step)
        chunks.append(rec.stop())
    assert chunks[3] is None  # one frame: discarded, and the next does not follow it
    kept = [c for c in chunks if c is not None]
    assert [c.index for c in kept] == [4, 5, 6, 7]
    assert [c.attrs["recording"] for c in kept] == [2] * 4
    assert [c.attrs["recording_chunk"] for c in kept] == [0, 1, 2, 3]
    assert [c.attrs["continues"] for c in kept] == [False, True, False, False]
    rec.start("morning")
    rec.add(obs_at(0), (0.0, 0.0), stamp=1.0)
    rec.add(obs_at(1), (0.0, 0.0), stamp=1.2)  # no step numbers: nothing said to continue
    assert rec.stop().attrs["continues"] is False


def test_a_recording_of_fewer_than_two_frames_is_discarded_and_keeps_its_index():
    rec = TrajectoryRecorder(next_index=3)
    rec.start("morning")
    rec.add(obs_at(0), (0.0, 0.0), stamp=1.0)
    assert rec.stop() is None and rec.next_index == 3


# -- whole sessions on the simulated base --------------------------------------------------------


@pytest.fixture
def base(request):
    with ScoutBaseSim(unique_channel(request.node.name)) as sim:
        yield sim


def real_world(base, tmp_path):
    return build_world(ScoutRealConfig(can_channel=base.channel, can_interface="virtual",
                                       camera=write_video(tmp_path / "drive.avi", 40),
                                       connect_timeout_s=0.5))


def test_a_scripted_session_records_whole_trajectories_and_leaves_the_robot_stopped(base, tmp_path):
    out = tmp_path / "real"
    script = [["r"], ["w", "w", "w"], [], [], ["a"], [], ["r"],  # trajectory 0: 6 steps, stop
              ["l", "r"], [], [], ["c"],  # trajectory 1: 3 steps, ends in a collision
              ["r", "w"], [], ["q"]]  # trajectory 2: 2 steps, open when q is pressed
    screen = io.StringIO()
    with real_world(base, tmp_path) as world:
        counts = world.teleop(out, world.dataset_attrs(), lighting="morning",
                              keys=ScriptedKeys(script), stream=screen)
        assert counts == {"written": 3, "frames": 11, "already_there": 0, "discarded": 0}
        assert base.motion_commands()[-1][1:] == (0.0, 0.0)  # zero is the last thing it heard
        assert base.pose[0] > 0.1  # it drove forward

        # a second session resumes the file: indices continue; "r r" ends a trajectory and starts
        # the next on the very next control step
        world.teleop(out, world.dataset_attrs(), lighting="morning",
                     keys=ScriptedKeys([["r"], [], ["r", "r"], [], ["q"]]), stream=io.StringIO())

    data = OfflineDataset.open(out, image_size=64)
    assert [t.name for t in data.trajectories] == [f"traj_0000{i}" for i in range(5)]
    assert [t.length for t in data.trajectories] == [6, 3, 2, 2, 2]
    # each session is one recording, its trajectories the chunks in order
    assert data.traj_recording.tolist() == [0, 0, 0, 1, 1] and data.traj_chunk.tolist() == [0, 1, 2, 0, 1]
    assert [t.attrs["recording_chunk"] for t in data.trajectories] == [0, 1, 2, 0, 1]
    # a step went unrecorded between each two of the first session (the key that ended one)
    assert data.traj_continues.tolist() == [False, False, False, False, True]
    # the odometry is not reset between the trajectories of a session: it runs on from the first
    assert data.odom[6, 0] >= data.odom[5, 0] - 1e-3 and data.odom[6, 0] > 0.1
    assert data.odom[9, 0] >= data.odom[8, 0] - 1e-3
    assert [t.lighting for t in data.trajectories] == ["morning", "afternoon", "afternoon", "morning", "morning"]
    assert [t.attrs["ended_by"] for t in data.trajectories] == ["stop", "collision", "quit", "stop", "quit"]
    first = data.actions[:6]
    assert np.allclose(first[:, 0], [0.0, 0.3, 0.3, 0.3, 0.3, 0.3])  # the command as sent
    assert np.allclose(first[:, 1], [0.0, 0.0, 0.0, 0.0, 0.2, 0.2])
    assert data.collisions.tolist() == [False] * 8 + [True] + [False] * 6
    assert np.all(np.diff(data.times[:6]) > 0.1)  # about one 5 Hz period apart
    assert np.isnan(data.load_gt_pose()).all()
    assert (data.attrs["scenario"], data.attrs["ground_truth"], data.attrs["camera_fov_deg"]) == \
        ("scout-real", False, 69.0)
    assert "trajectory 1 written: 3 frames, afternoon, ends in a collision" in screen.getvalue()
    assert "REC #0 morning" in screen.getvalue() and "battery 26.1 V" in screen.getvalue()


def test_ctrl_c_stops_the_robot_and_keeps_the_open_trajectory(base, tmp_path):
    class Interrupting(ScriptedKeys):
        def __init__(self):
            super().__init__([["r", "w", "w"], [], []])
            self.calls = 0

        def read(self, timeout_s):
            self.calls += 1
            if self.calls == 4:
                raise KeyboardInterrupt
            return super().read(timeout_s)

    out = tmp_path / "real"
    with real_world(base, tmp_path) as world:
        with pytest.raises(KeyboardInterrupt):
            world.teleop(out, world.dataset_attrs(), keys=Interrupting(), stream=io.StringIO())
        assert base.motion_commands()[-1][1:] == (0.0, 0.0)
        assert not world.driver.enabled
    data = OfflineDataset.open(out)
    assert [t.length for t in data.trajectories] == [3]
    assert data.trajectories[0].attrs["ended_by"] == "interrupted"


# -- the command line ----------------------------------------------------------------------------


def test_collect_teleop_without_a_terminal_fails_in_one_line(base, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    out = tmp_path / "real"
    code = main(["collect", "--world", "scout-real", "--teleop", "--out", str(out),
                 "--set", "world.can_interface=virtual", "--set", f"world.can_channel={base.channel}",
                 "--set", f"world.camera={write_video(tmp_path / 'v.avi', 5)}",
                 "--set", "collect.lighting=afternoon"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "needs an interactive terminal" in err[0]
    assert not out.exists()


def test_collect_teleop_in_a_world_without_teleoperation_names_scout_real(tmp_path):
    pm = load_plugins(autoload=False, extra=[("toy", ToyPlugin())])
    args = build_parser().parse_args(["collect", "--world", "toy-world", "--teleop",
                                      "--out", str(tmp_path / "x")])
    with pytest.raises(ConfigError, match="^world 'toy-world' has no teleoperation; use scout-real$"):
        run_collect(args, pm)
