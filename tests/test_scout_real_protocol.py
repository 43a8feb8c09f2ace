"""The Scout mini CAN protocol v2 byte by byte, and wheel odometry, without any bus."""

import math

import pytest
from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.odometry import DifferentialDriveOdometry


def test_motion_command_matches_the_manuals_examples():
    assert p.encode_motion_command(0.15, 0.0) == bytes.fromhex("0096000000000000")
    assert p.encode_motion_command(0.0, 0.05) == bytes.fromhex("0000003200000000")


def test_motion_command_is_big_endian_twos_complement():
    assert p.encode_motion_command(-0.15, -0.05) == bytes.fromhex("ff6a ffce 0000 0000")


def test_motion_command_clamps_to_the_robot_limits():
    assert p.decode_motion_command(p.encode_motion_command(5.0, 10.0)) == (3.0, 2.523)
    assert p.decode_motion_command(p.encode_motion_command(-5.0, -10.0)) == (-3.0, -2.523)


def test_motion_command_clamps_to_a_lower_configured_maximum():
    data = p.encode_motion_command(2.0, -2.0, max_linear=0.5, max_angular=0.4)
    assert data == bytes.fromhex("01f4 fe70 0000 0000")  # 500 mm/s, -400 mrad/s


def test_motion_command_refuses_nan():
    with pytest.raises(ValueError, match="not finite"):
        p.encode_motion_command(float("nan"), 0.0)


def test_control_mode_request_selects_can_command_mode():
    assert p.encode_control_mode(p.MODE_CAN) == bytes.fromhex("0100000000000000")


def test_system_state_decodes_state_mode_voltage_and_errors():
    data = bytes.fromhex("01 03 0105 0104 00 07")  # e-stop, remote, 26.1 V, motor driver + ...
    state = p.decode_system_state(data)
    assert (state.vehicle_state, state.control_mode, state.error_code) == (1, 3, 0x0104)
    assert state.voltage == pytest.approx(26.1)
    assert state.vehicle_state_name == "e-stop" and state.control_mode_name == "remote control"
    assert p.describe_errors(0x0104) == "remote signal lost, motor driver"


def test_motion_state_and_odometry_decode():
    assert p.decode_motion_state(bytes.fromhex("0096 ffce 0000 0000")) == p.MotionState(0.15, -0.05)
    odo = p.decode_wheel_odometry(bytes.fromhex("00000064 ffffff9c"))
    assert (odo.left_mm, odo.right_mm) == (100, -100)


def test_odometry_integrates_straight_and_turning_motion():
    odo = DifferentialDriveOdometry(track_width=0.5)
    odo.update(1000, 2000)  # the first reading is the reference only
    odo.update(2000, 3000)  # both wheels 1 m: straight ahead
    assert odo.pose == pytest.approx((1.0, 0.0, 0.0))
    odo.reset()
    # turning in place by pi/2: right wheel +b*pi/4, left wheel -b*pi/4
    quarter = round(1000 * 0.5 * math.pi / 4)
    odo.update(0, 0)
    for k in range(1, 11):
        odo.update(-k * quarter // 10, k * quarter // 10)
    x, y, yaw = odo.pose
    assert abs(x) < 1e-3 and abs(y) < 1e-3 and yaw == pytest.approx(math.pi / 2, abs=2e-3)


def test_odometry_is_exact_over_a_long_gap_between_frames():
    """One 0x311 after a second of driving an arc (a stalled reader): the counters cover the
    whole arc, and the pose lands where the arc ends, not a chord's worth short of it."""
    track, v, w, seconds = 0.42, 0.3, 1.2, 1.0
    odo = DifferentialDriveOdometry(track_width=track)
    odo.update(0, 0)
    left, right = 1000 * (v - 0.5 * w * track) * seconds, 1000 * (v + 0.5 * w * track) * seconds
    odo.update(round(left), round(right))
    yaw = w * seconds
    end = (v / w * math.sin(yaw), v / w * (1.0 - math.cos(yaw)))  # the arc's end from the origin
    assert math.dist(odo.pose[:2], end) < 0.002  # the mid-heading rule is 17 mm off here
    assert odo.pose[2] == pytest.approx(yaw, abs=0.005)


def test_odometry_survives_counter_wraparound():
    odo = DifferentialDriveOdometry(track_width=0.42)
    top = 2**31 - 1
    odo.update(top - 500, top - 500)
    odo.update(-(2**31) + 499, -(2**31) + 499)  # both counters wrapped after 1000 mm
    assert odo.pose == pytest.approx((1.0, 0.0, 0.0))
