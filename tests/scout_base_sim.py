"""A Scout mini base for tests: the robot's side of CAN protocol version 2 on a python-can bus.

It answers 0x421 by switching its control mode (unless told not to), obeys 0x111 only in CAN
command mode and in the normal vehicle state, stops by itself 500 ms after the last 0x111, and
emits 0x211 every 100 ms and 0x221 and 0x311 every 20 ms (0x151 instead of 0x221 when it plays
protocol version 1 firmware). Its wheel counters integrate the commanded motion with
differential-drive kinematics; ``pose`` is its exact (arc-integrated) pose, the ground truth the
adapter's odometry is checked against.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass

import can
from scaleframe_worlds.scout_real import protocol as p

TICK = 0.02  # 0x221 / 0x311 period
STATUS_EVERY = 5  # 0x211 every 5 ticks = 100 ms
ROBOT_TIMEOUT = 0.5  # the base stops after this long without 0x111


@dataclass(frozen=True)
class Received:
    """A frame the base heard, with the sender's timestamp (time.time())."""

    timestamp: float
    can_id: int
    data: bytes


def unique_channel(name: str) -> str:
    """A virtual CAN channel no other test uses (buses on one channel hear each other)."""
    return f"{name}-{uuid.uuid4().hex[:8]}"


class ScoutBaseSim:
    def __init__(
        self,
        channel: str,
        *,
        protocol: int = 2,
        answers_mode_request: bool = True,
        control_mode: int = p.MODE_STANDBY,
        vehicle_state: int = p.VEHICLE_NORMAL,
        error_code: int = 0,
        track_width: float = 0.42,
        start_counters_mm: tuple[int, int] = (123_456, -98_765),
    ) -> None:
        self.channel = channel
        self.protocol = protocol
        self.answers_mode_request = answers_mode_request
        self.control_mode = control_mode
        self.vehicle_state = vehicle_state
        self.error_code = error_code
        self.track_width = track_width
        self._bus = can.Bus(channel=channel, interface="virtual")
        self._lock = threading.Lock()
        self.received: list[Received] = []
        self._command = (0.0, 0.0)
        self._command_stamp = -math.inf
        self._left_mm = float(start_counters_mm[0])
        self._right_mm = float(start_counters_mm[1])
        self._x = self._y = self._yaw = 0.0
        self._last_motion = (0.0, 0.0)  # what 0x221 reports
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scout-base-sim", daemon=True)
        self._thread.start()

    # -- what tests use --------------------------------------------------------------------

    def set_state(self, *, vehicle_state: int | None = None, control_mode: int | None = None,
                  error_code: int | None = None) -> None:
        with self._lock:
            if vehicle_state is not None:
                self.vehicle_state = vehicle_state
            if control_mode is not None:
                self.control_mode = control_mode
            if error_code is not None:
                self.error_code = error_code

    def frames(self, can_id: int) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.can_id == can_id]

    def motion_commands(self) -> list[tuple[float, float, float]]:
        """(timestamp, v, w) of every 0x111 heard."""
        return [(r.timestamp, *p.decode_motion_command(r.data))
                for r in self.frames(p.MOTION_COMMAND)]

    @property
    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            return (self._x, self._y, self._yaw)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._bus.shutdown()

    def __enter__(self) -> ScoutBaseSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the base --------------------------------------------------------------------------

    def _run(self) -> None:
        next_tick = time.monotonic()
        last = next_tick
        count = 0
        while not self._stop.is_set():
            wait = next_tick - time.monotonic()
            if wait > 0:
                msg = self._bus.recv(timeout=wait)
                if msg is not None:
                    self._hear(msg)
                continue
            now = time.monotonic()
            self._integrate(now - last)
            last = now
            self._emit(count)
            count += 1
            next_tick += TICK

    def _hear(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        with self._lock:
            self.received.append(Received(msg.timestamp, msg.arbitration_id, data))
            if msg.arbitration_id == p.CONTROL_MODE_COMMAND and self.answers_mode_request \
                    and self.control_mode != p.MODE_REMOTE:  # the remote has priority
                self.control_mode = data[0]
            elif msg.arbitration_id == p.MOTION_COMMAND and self.control_mode == p.MODE_CAN:
                self._command = p.decode_motion_command(data)
                self._command_stamp = time.monotonic()

    def _integrate(self, dt: float) -> None:
        with self._lock:
            obeys = (self.control_mode == p.MODE_CAN and self.vehicle_state == p.VEHICLE_NORMAL
                     and time.monotonic() - self._command_stamp <= ROBOT_TIMEOUT)
            v, w = self._command if obeys else (0.0, 0.0)
            half = 0.5 * w * self.track_width
            self._left_mm += 1000.0 * (v - half) * dt
            self._right_mm += 1000.0 * (v + half) * dt
            # exact motion along an arc of constant (v, w)
            if abs(w) < 1e-9:
                self._x += v * dt * math.cos(self._yaw)
                self._y += v * dt * math.sin(self._yaw)
            else:
                yaw = self._yaw + w * dt
                self._x += v / w * (math.sin(yaw) - math.sin(self._yaw))
                self._y -= v / w * (math.cos(yaw) - math.cos(self._yaw))
                self._yaw = yaw
            self._last_motion = (v, w)

    def _emit(self, count: int) -> None:
        with self._lock:
            v, w = self._last_motion
            state = p.SystemState(self.vehicle_state, self.control_mode, 26.1, self.error_code)
            left, right = round(self._left_mm), round(self._right_mm)
        frames = []
        if self.protocol == 1:
            frames.append((p.V1_MOTION_STATE, p.encode_motion_state(v, w)))
        else:
            frames.append((p.MOTION_STATE, p.encode_motion_state(v, w)))
            frames.append((p.WHEEL_ODOMETRY, p.encode_wheel_odometry(left, right)))
            if count % STATUS_EVERY == 0:
                frames.append((p.SYSTEM_STATE, p.encode_system_state(state, count // 5)))
        for can_id, data in frames:
            self._bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
