"""The AgileX Scout mini CAN protocol, version 2: frame ids, encoding and decoding.

Pure functions on bytes, no bus and no threads, so every byte can be checked in a test.
CAN 2.0B at 500 kbit/s, standard 11-bit ids; every multi-byte field is big-endian two's
complement (``struct`` format ``>``).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

# -- frame ids ---------------------------------------------------------------------------------

# host -> robot
MOTION_COMMAND = 0x111  # every 20 ms; the robot stops by itself after 500 ms without one
LIGHT_COMMAND = 0x121
CONTROL_MODE_COMMAND = 0x421  # data[0] = 1 selects CAN command mode
CLEAR_ERRORS_COMMAND = 0x441

# robot -> host
SYSTEM_STATE = 0x211  # 100 ms
MOTION_STATE = 0x221  # 20 ms
RC_STATE = 0x241  # remote control state (version 2 only)
WHEEL_ODOMETRY = 0x311  # 20 ms
V1_MOTION_STATE = 0x151  # only firmware speaking protocol version 1 sends this

V2_MARKERS = frozenset({MOTION_STATE, RC_STATE})
V1_MARKERS = frozenset({V1_MOTION_STATE})

# -- robot limits (the SDK does not clamp in version 2, so the adapter must) -------------------

ROBOT_MAX_LINEAR = 3.0  # m/s
ROBOT_MAX_ANGULAR = 2.5235  # rad/s

# 0x211 byte 0
VEHICLE_NORMAL, VEHICLE_ESTOP, VEHICLE_EXCEPTION = 0, 1, 2
VEHICLE_STATES = {VEHICLE_NORMAL: "normal", VEHICLE_ESTOP: "e-stop", VEHICLE_EXCEPTION: "exception"}

# 0x211 byte 1 (also the value sent in 0x421)
MODE_STANDBY, MODE_CAN, MODE_SERIAL, MODE_REMOTE = 0, 1, 2, 3
CONTROL_MODES = {MODE_STANDBY: "standby", MODE_CAN: "CAN command", MODE_SERIAL: "serial",
                 MODE_REMOTE: "remote control"}

# 0x211 error bits
ERROR_BITS = {
    0x0001: "battery fault",
    0x0002: "battery warning",
    0x0004: "remote signal lost",
    0x0008: "motor 1 communication",
    0x0010: "motor 2 communication",
    0x0020: "motor 3 communication",
    0x0040: "motor 4 communication",
    0x0100: "motor driver",
    0x0200: "host communication",
}


def describe_errors(code: int) -> str:
    """``0x0101`` -> ``"battery fault, motor driver"`` (unknown bits shown in hex)."""
    names = [name for bit, name in ERROR_BITS.items() if code & bit]
    unknown = code & ~sum(ERROR_BITS)
    if unknown:
        names.append(f"unknown bits 0x{unknown:04x}")
    return ", ".join(names) or "none"


# -- host -> robot -----------------------------------------------------------------------------


def _to_units(value: float, scale: float, limit: float) -> int:
    # Clamp in integer units, rounding the limit down: 2.5235 rad/s must never encode as 2524.
    top = math.floor(limit * scale + 1e-9)
    return max(-top, min(top, round(value * scale)))


def encode_motion_command(linear: float, angular: float,
                          max_linear: float = ROBOT_MAX_LINEAR,
                          max_angular: float = ROBOT_MAX_ANGULAR) -> bytes:
    """0x111: ``>hhhh`` = linear mm/s, angular 0.001 rad/s, lateral 0, steering 0.

    Clamps to the smaller of the given maxima and the robot's limits. ``encode(0.15, 0)`` is
    ``00 96 00 00 00 00 00 00``; ``encode(0, 0.05)`` is ``00 00 00 32 00 00 00 00``.
    """
    if not (math.isfinite(linear) and math.isfinite(angular)):
        raise ValueError(f"motion command ({linear}, {angular}) is not finite")
    lin = _to_units(linear, 1000.0, min(max_linear, ROBOT_MAX_LINEAR))
    ang = _to_units(angular, 1000.0, min(max_angular, ROBOT_MAX_ANGULAR))
    return struct.pack(">hhhh", lin, ang, 0, 0)


def encode_control_mode(mode: int) -> bytes:
    """0x421: byte 0 is the mode (1 = CAN command, 0 = standby); the rest is zero."""
    return bytes([mode]) + bytes(7)


# -- robot -> host -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SystemState:
    """0x211: ``[vehicle_state, control_mode, voltage u16 x 0.1 V, error u16, reserved, count]``."""

    vehicle_state: int
    control_mode: int
    voltage: float  # V
    error_code: int

    @property
    def vehicle_state_name(self) -> str:
        return VEHICLE_STATES.get(self.vehicle_state, f"unknown ({self.vehicle_state})")

    @property
    def control_mode_name(self) -> str:
        return CONTROL_MODES.get(self.control_mode, f"unknown ({self.control_mode})")


@dataclass(frozen=True)
class MotionState:
    """0x221: the velocities the robot reports, in m/s and rad/s."""

    linear: float
    angular: float


@dataclass(frozen=True)
class WheelOdometry:
    """0x311: cumulative left and right wheel distance, in mm (int32, may wrap)."""

    left_mm: int
    right_mm: int


def decode_system_state(data: bytes) -> SystemState:
    state, mode, voltage, error = struct.unpack_from(">BBHH", data)
    return SystemState(state, mode, voltage * 0.1, error)


def decode_motion_state(data: bytes) -> MotionState:
    linear, angular, _lateral, _steering = struct.unpack_from(">hhhh", data)
    return MotionState(linear / 1000.0, angular / 1000.0)


def decode_wheel_odometry(data: bytes) -> WheelOdometry:
    left, right = struct.unpack_from(">ii", data)
    return WheelOdometry(left, right)


def encode_system_state(state: SystemState, count: int = 0) -> bytes:
    """The robot's side of 0x211 (used by test doubles of the base)."""
    return struct.pack(">BBHHBB", state.vehicle_state, state.control_mode,
                       round(state.voltage * 10), state.error_code, 0, count & 0xFF)


def encode_motion_state(linear: float, angular: float) -> bytes:
    """The robot's side of 0x221."""
    return struct.pack(">hhhh", round(linear * 1000), round(angular * 1000), 0, 0)


def encode_wheel_odometry(left_mm: int, right_mm: int) -> bytes:
    """The robot's side of 0x311; values wrap like the robot's int32 counters."""
    def wrap(v: int) -> int:
        return (v + 2**31) % 2**32 - 2**31
    return struct.pack(">ii", wrap(left_mm), wrap(right_mm))


def decode_motion_command(data: bytes) -> tuple[float, float]:
    """0x111 back to (m/s, rad/s) (used by test doubles of the base)."""
    linear, angular, _lateral, _steering = struct.unpack_from(">hhhh", data)
    return linear / 1000.0, angular / 1000.0


def sent_command(linear: float, angular: float, max_linear: float = ROBOT_MAX_LINEAR,
                 max_angular: float = ROBOT_MAX_ANGULAR) -> tuple[float, float]:
    """The (m/s, rad/s) a 0x111 frame carries for this command: clamped and quantised."""
    return decode_motion_command(encode_motion_command(linear, angular, max_linear, max_angular))
