"""Settings of the ``scout-real`` world (``[world]`` with ``name = "scout-real"``)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from scaleframe_worlds.scout_real.protocol import ROBOT_MAX_ANGULAR, ROBOT_MAX_LINEAR

from scaleframe.components import ComponentConfig


class ScoutRealConfig(ComponentConfig):
    """The real Scout mini on a CAN channel, with a forward camera."""

    # CAN
    can_channel: str = "can0"
    can_interface: str = "socketcan"  # python-can interface; "virtual" in tests
    # camera: a device path (/dev/video4), an index (4), a video file, or "realsense"
    camera: str | int = 0
    image_size: int = Field(64, gt=0)  # frames are image_size x image_size RGB, as in simulation
    resize: Literal["center-crop", "stretch"] = "center-crop"
    camera_timeout_s: float = Field(1.0, gt=0)  # no new frame for this long is a camera failure
    camera_max_failures: int = Field(5, ge=1)  # failed reads in a row that are a failure
    # motion: lower maxima than the robot's own limits (3.0 m/s, 2.5235 rad/s) for a first run
    max_linear: float = Field(1.0, gt=0, le=ROBOT_MAX_LINEAR)
    max_angular: float = Field(1.0, gt=0, le=ROBOT_MAX_ANGULAR)
    control_rate_hz: float = Field(5.0, gt=0)  # World.step rate
    command_rate_hz: float = Field(50.0, ge=50, le=200)  # 0x111 rate; the robot needs >= 50 Hz
    # dead-man: zero velocity when no command came for this long; 200 ms puts the zero on the wire
    # with 50 ms to spare inside 250 ms (the robot's own timeout, 500 ms, is the second line)
    command_timeout_s: float = Field(0.2, gt=0, lt=0.5)
    # no 0x211 for this long is CAN silence; no 0x221 or 0x311 for this long, a frozen speed or pose
    status_timeout_s: float = Field(0.5, gt=0)
    connect_timeout_s: float = Field(1.0, gt=0)  # for the first frames and the 0x421 answer
    # effective track of the wheel odometry (m); calibrate by turning in place
    track_width: float = Field(0.42, gt=0)
    tolerated_error_bits: int = Field(0, ge=0, le=0xFFFF)  # e.g. 0x0002 to drive on a battery warning
    log_path: Path | None = None  # JSON lines: every CAN frame sent and received
    # recorded in a dataset's attributes: the lens's horizontal field of view (a D435's colour stream)
    camera_fov_deg: float = Field(69.0, gt=0, lt=180)
    # keyboard teleoperation: key presses from zero to the maximum, so a step is max / steps
    teleop_linear_steps: int = Field(10, ge=1)
    teleop_angular_steps: int = Field(5, ge=1)
