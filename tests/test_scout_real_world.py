"""The scout-real World on a simulated base (virtual CAN) and a video file as its camera."""

import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.camera import Camera, CameraError
from scaleframe_worlds.scout_real.can_driver import DriveRefused, ScoutCanDriver, ScoutError
from scaleframe_worlds.scout_real.config import ScoutRealConfig
from scaleframe_worlds.scout_real.plugin import build_world
from scaleframe_worlds.scout_real.world import ScoutRealWorld
from scout_base_sim import BaseInSenderProcess, ScoutBaseSim, unique_channel

from scaleframe.config import load_config
from scaleframe.errors import ConfigError
from scaleframe.interfaces import World
from scaleframe.plugins import load_plugins


def write_video(path, n_frames):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (160, 120))
    for k in range(n_frames):
        frame = np.zeros((120, 160, 3), np.uint8)
        frame[:] = (0, 0, 255) if k % 2 == 0 else (255, 0, 0)
        writer.write(frame)
    writer.release()
    return str(path)


@pytest.fixture
def base(request):
    with ScoutBaseSim(unique_channel(request.node.name)) as sim:
        yield sim


def config_for(base, tmp_path, n_frames=20, **fields):
    return ScoutRealConfig(can_channel=base.channel, can_interface="virtual",
                           camera=write_video(tmp_path / "run.avi", n_frames),
                           connect_timeout_s=0.5, **fields)


def zero_then_silent(base, since):
    """The base's last motion command is zero and none came after ``since`` + 60 ms."""
    time.sleep(0.1)
    commands = base.motion_commands()
    return commands[-1][1:] == (0.0, 0.0) and not [t for t, *_ in commands if t > since + 0.06]


def test_observation_and_action_match_the_simulated_world(base, tmp_path):
    world = build_world(config_for(base, tmp_path))
    try:
        assert isinstance(world, World) and world.control_rate_hz == 5.0
        obs, info = world.reset(seed=0)
        assert world.observation_space.contains(obs)
        assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
        assert obs["odom"].dtype == np.float32 and obs["odom"].shape == (3,)
        assert info["pose"] is None and info["collision"] is False
        assert world.action_space.shape == (2,) and world.action_space.dtype == np.float32
        start = time.monotonic()
        for _ in range(3):
            obs, reward, terminated, truncated, info = world.step(np.array([0.4, 0.0], np.float32))
        assert time.monotonic() - start >= 3 * 0.2 - 0.05  # paced at 5 Hz
        assert world.observation_space.contains(obs)
        assert (reward, terminated, truncated, info["collision"]) == (-1.0, False, False, False)
        assert obs["odom"][0] > 0.1  # the wheels turned and the odometry followed
        assert info["battery_voltage"] == pytest.approx(26.1)
    finally:
        world.close()
    assert zero_then_silent(base, time.monotonic())


def test_actions_are_clipped_to_the_configured_maxima(base, tmp_path):
    with build_world(config_for(base, tmp_path, max_linear=0.5, max_angular=0.3)) as world:
        world.reset()
        *_, info = world.step(np.array([3.0, -2.0], np.float32))
    assert info["command"] == (0.5, -0.3)
    assert (0.5, -0.3) in {(v, w) for _, v, w in base.motion_commands()}


class InterruptingCamera:
    """A camera whose operator presses Ctrl-C during the ``at``-th read."""

    def __init__(self, camera: Camera, at: int) -> None:
        self.camera, self.at, self.reads = camera, at, 0

    def read(self):
        self.reads += 1
        if self.reads == self.at:
            raise KeyboardInterrupt
        return self.camera.read()

    def close(self):
        self.camera.close()


def test_ctrl_c_in_step_stops_the_robot_before_it_propagates(base, tmp_path):
    config = config_for(base, tmp_path)
    world = ScoutRealWorld(config, camera=InterruptingCamera(Camera(config.camera), at=3))
    try:
        world.reset()
        world.step(np.array([0.5, 0.0], np.float32))
        with pytest.raises(KeyboardInterrupt):
            world.step(np.array([0.5, 0.0], np.float32))
        stopped_at = time.monotonic()
        assert not world.driver.enabled
        assert zero_then_silent(base, stopped_at)
    finally:
        world.close()


def test_a_camera_that_stops_stops_the_robot_and_says_so(base, tmp_path):
    with build_world(config_for(base, tmp_path, n_frames=3)) as world:
        world.reset()  # frame 1
        world.step(np.array([0.5, 0.0], np.float32))  # frame 2
        world.step(np.array([0.5, 0.0], np.float32))  # frame 3
        with pytest.raises(CameraError, match="end of the video.*; the robot was stopped"):
            world.step(np.array([0.5, 0.0], np.float32))
        assert zero_then_silent(base, time.monotonic())


def test_an_e_stop_during_a_run_stops_the_robot_and_says_so(base, tmp_path):
    with build_world(config_for(base, tmp_path)) as world:
        world.reset()
        world.step(np.array([0.5, 0.0], np.float32))
        base.set_state(vehicle_state=p.VEHICLE_ESTOP)
        with pytest.raises(DriveRefused, match="emergency stop.*; the robot was stopped"):
            for _ in range(3):
                world.step(np.array([0.5, 0.0], np.float32))
        assert zero_then_silent(base, time.monotonic())


def test_reset_after_a_fault_drives_again(base, tmp_path):
    with build_world(config_for(base, tmp_path)) as world:
        world.reset()
        base.set_state(vehicle_state=p.VEHICLE_ESTOP)
        time.sleep(0.15)
        with pytest.raises(DriveRefused):
            world.step(np.array([0.5, 0.0], np.float32))
        base.set_state(vehicle_state=p.VEHICLE_NORMAL)  # the operator released the e-stop
        time.sleep(0.15)
        obs, _ = world.reset()
        assert np.allclose(obs["odom"], 0.0)
        world.step(np.array([0.3, 0.0], np.float32))
        assert base.motion_commands()[-1][1:] == (0.3, 0.0)


def test_scout_real_is_a_registered_world_configured_from_the_command_line():
    pm = load_plugins()
    assert "scout-real" in pm.names("world")
    config = load_config(pm, overrides=["world.name=scout-real", "world.can_channel=can1",
                                        "world.camera=/dev/video4", "world.max_linear=0.8"])
    world = config["world"].config
    assert (world.can_channel, world.camera, world.max_linear) == ("can1", "/dev/video4", 0.8)
    assert load_config(pm, overrides=["world.name=scout-real", "world.camera=4"]
                       )["world"].config.camera == 4


@pytest.mark.parametrize(
    ("override", "message"),
    [("world.max_linear=4.0", "world.max_linear.*less than or equal to 3"),
     ("world.max_angular=3.0", "world.max_angular.*less than or equal to 2.5235"),
     ("world.command_timeout_s=0.5", "world.command_timeout_s.*less than 0.5"),
     ("world.can_chanel=can0", "did you mean world.can_channel")],
)
def test_bad_settings_are_one_line_config_errors(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(load_plugins(), overrides=["world.name=scout-real", override])


def test_the_plugin_imports_without_python_can_and_says_how_to_install_it(tmp_path):
    script = (
        "import sys; sys.modules['can'] = None\n"  # python-can made unimportable
        "from scaleframe.errors import ConfigError\n"
        "from scaleframe_worlds.scout_real import plugin\n"
        "[component] = plugin.scaleframe_components()\n"
        "try:\n"
        "    component.factory(component.config(camera='x.avi'))\n"
        "except ConfigError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == ("the scout-real world needs python-can, which is not installed: "
                   "pip install 'scaleframe[real]'")


def test_a_nan_action_stops_the_robot(base, tmp_path):
    with build_world(config_for(base, tmp_path)) as world:
        world.reset()
        world.step(np.array([0.5, 0.0], np.float32))
        with pytest.raises(ValueError, match="not finite"):
            world.step(np.array([np.nan, 0.0], np.float32))
        assert zero_then_silent(base, time.monotonic())


def test_reset_while_the_robot_is_silent_refuses_in_one_line(base, tmp_path):
    with build_world(config_for(base, tmp_path)) as world:
        world.reset()
        world.step(np.array([0.3, 0.0], np.float32))
        base.silence()  # the robot goes quiet; its last 0x211 said "CAN command mode"
        time.sleep(0.1)
        with pytest.raises(ScoutError) as refused:
            world.reset()
    message = str(refused.value)
    assert "\n" not in message and "did not enter" not in message and "reports control mode" not in message
    assert message.startswith(f"no frames from the robot on {base.channel} for 0.")
    assert "(it has gone silent)" in message and message.endswith("; the robot was stopped")


def test_a_step_renews_its_command_while_it_waits_so_a_slow_rate_does_not_trip_the_dead_man(base, tmp_path):
    with build_world(config_for(base, tmp_path, control_rate_hz=2.0)) as world:  # 500 ms a step
        world.reset()
        start = time.monotonic()
        for _ in range(3):
            world.step(np.array([0.4, 0.0], np.float32))
        commands = [(v, w) for t, v, w in base.motion_commands() if t > start + 0.05]
    assert commands.count((0.4, 0.0)) > 50 and (0.0, 0.0) not in commands


def test_the_world_drives_a_driver_in_process_mode(tmp_path):
    with BaseInSenderProcess() as base:
        config = ScoutRealConfig(can_channel=base.channel, can_interface="virtual",
                                 camera=write_video(tmp_path / "run.avi", 10), connect_timeout_s=2.0)
        driver = ScoutCanDriver(base.channel, "virtual", bus_factory=base.bus_factory,
                                connect_timeout_s=config.connect_timeout_s)
        with ScoutRealWorld(config, driver=driver) as world:
            assert world.driver.mode == "process"
            world.reset()
            for _ in range(3):
                obs, *_, info = world.step(np.array([0.4, 0.0], np.float32))
            assert obs["odom"][0] > 0.1 and info["battery_voltage"] == pytest.approx(26.1)
        assert base.wait_until_gone()
        assert base.motion_commands()[-1][1:] == (0.0, 0.0)
