"""The CAN driver of the Scout mini: command mode, a 50 Hz motion sender, status and odometry.

Threads:

- the *receiver* reads every frame, decodes 0x211 (system state), 0x221 (motion state) and 0x311
  (wheel odometry), detects the protocol version and keeps the latest of each;
- the *sender* (only while enabled) sends 0x111 every 20 ms. It sends the last commanded
  velocity while commands keep coming, and zero once none has come for ``command_timeout_s``
  (250 ms): a caller that hangs must not leave the robot driving on its last command. A Python
  sender is preferred over kernel periodic sends for exactly that reason. The zero is sent on
  the last tick before the timeout would pass, so it is on the wire within 250 ms.

Any fault seen while enabled (e-stop, the remote taking over, error bits, CAN silence) is
latched: the sender sends zero and :meth:`ScoutCanDriver.command` raises :class:`DriveRefused`
naming the fault, until :meth:`ScoutCanDriver.enable` is called again.

Every frame sent and received is logged through python logging (DEBUG) and, when a log path is
given, as one JSON line per frame.
"""

from __future__ import annotations

import atexit
import json
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO
from weakref import WeakSet

from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.odometry import DifferentialDriveOdometry

from scaleframe.errors import ConfigError, ScaleframeError

log = logging.getLogger("scaleframe.scout_real.can")

BRING_UP_HINT = "ip link set {channel} up type can bitrate 500000"
REMOTE_HINT = "set the remote's control-mode switch to command mode (see the vendor manual)"

# Drivers not yet closed; at interpreter exit each is stopped (zero, then silence) instead of its
# daemon threads vanishing mid-command.
_open_drivers: WeakSet[ScoutCanDriver] = WeakSet()


@atexit.register
def _close_open_drivers() -> None:
    for driver in list(_open_drivers):
        driver.close()


class ScoutError(ScaleframeError):
    """The robot or its bus is not in a state the adapter can drive in; the message says why."""


class DriveRefused(ScoutError):
    """The robot refuses motion (e-stop, remote control, error bits, protocol, silence)."""


def import_can() -> ModuleType:
    """python-can, or a one-line ConfigError saying how to install it."""
    try:
        import can
    except ImportError:
        raise ConfigError("the scout-real world needs python-can, which is not installed: "
                          "pip install 'scaleframe[real]'") from None
    return can


@dataclass(frozen=True)
class ScoutStatus:
    """A snapshot of what the robot last reported (``None`` where nothing has come yet)."""

    protocol: int | None
    system: p.SystemState | None
    motion: p.MotionState | None
    status_age_s: float | None  # seconds since the last 0x211
    pose: tuple[float, float, float]  # wheel odometry since the last reset
    enabled: bool
    fault: str | None


class FrameLog:
    """One JSON object per line: every frame (``tx``/``rx``) and every driver event."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: TextIO | None = self.path.open("a", encoding="utf-8")
        self._lock = threading.Lock()

    def write(self, record: dict[str, Any]) -> None:
        line = json.dumps({"t": round(time.time(), 6), **record})
        with self._lock:
            if self._file is not None:
                self._file.write(line + "\n")

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


class ScoutCanDriver:
    """Drives a Scout mini (CAN protocol version 2) on one CAN channel.

    ``max_linear`` / ``max_angular`` are the configured maxima; commands are clamped to the
    smaller of these and the robot's limits (3.0 m/s, 2.5235 rad/s). ``track_width`` is the
    effective track of the odometry (see :mod:`scaleframe_worlds.scout_real.odometry`).
    Pass ``bus`` to use an already opened python-can bus (it is shut down on close).
    """

    def __init__(
        self,
        channel: str = "can0",
        interface: str = "socketcan",
        *,
        max_linear: float = p.ROBOT_MAX_LINEAR,
        max_angular: float = p.ROBOT_MAX_ANGULAR,
        track_width: float = 0.42,
        send_rate_hz: float = 50.0,
        command_timeout_s: float = 0.25,
        status_timeout_s: float = 0.5,
        connect_timeout_s: float = 1.0,
        tolerated_error_bits: int = 0,
        log_path: str | Path | None = None,
        bus: Any = None,
    ) -> None:
        self.channel = channel
        self.interface = interface
        self.max_linear = min(max_linear, p.ROBOT_MAX_LINEAR)
        self.max_angular = min(max_angular, p.ROBOT_MAX_ANGULAR)
        self.period = 1.0 / send_rate_hz
        self.command_timeout_s = command_timeout_s
        self.status_timeout_s = status_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.tolerated_error_bits = tolerated_error_bits

        self._can = import_can()
        self._frame_log = FrameLog(log_path) if log_path is not None else None
        if bus is None:
            try:
                bus = self._can.Bus(channel=channel, interface=interface)
            except (self._can.CanError, OSError, ValueError, ImportError) as exc:
                self._close_log()
                raise ScoutError(
                    f"cannot open CAN channel {channel!r} ({interface}): {exc}; on the robot "
                    f"bring it up with `{BRING_UP_HINT.format(channel=channel)}`") from None
        self._bus = bus

        # Everything below is shared between the threads and guarded by _cond's lock.
        self._cond = threading.Condition()
        self._protocol: int | None = None
        self._system: p.SystemState | None = None
        self._system_count = 0  # 0x211 frames received, to wait for a fresh one
        self._system_stamp: float | None = None  # time.monotonic() of the last 0x211
        self._motion: p.MotionState | None = None
        self._odometry = DifferentialDriveOdometry(track_width)
        self._target = (0.0, 0.0)
        self._target_stamp = 0.0
        self._deadman = False
        self._fault: str | None = None
        self._halting = False
        self._zeros_sent = 0

        self._send_lock = threading.Lock()  # the sender thread and the caller both send
        self._stop_receiver = threading.Event()
        self._stop_sender = threading.Event()
        self._sender: threading.Thread | None = None
        self._closed = False
        self._receiver = threading.Thread(target=self._receive_loop, name="scout-can-rx",
                                          daemon=True)
        self._receiver.start()
        _open_drivers.add(self)
        self._event("open", channel=channel, interface=interface)

    # -- public API ------------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """True while the sender runs and no fault is latched."""
        return self._sender is not None and self._sender.is_alive() and self._fault is None

    def enable(self) -> None:
        """Detect the protocol, enter CAN command mode (0x421), check faults, start sending.

        Raises :class:`DriveRefused` (v1 firmware, e-stop, error bits, remote control) or
        :class:`ScoutError` (no frames, no answer to 0x421). Safe to call again after a fault.
        """
        self._check_open()
        self.halt()
        with self._cond:
            self._fault = None
        self._wait_for_protocol()
        with self._cond:
            refusal = self._refusal(self._system, ignore_mode=True)
        if refusal:
            raise DriveRefused(refusal)
        self._enter_command_mode()
        with self._cond:
            refusal = self._refusal(self._system, ignore_mode=False)
            if refusal:
                raise DriveRefused(refusal)
            self._odometry.reset()
            self._target = (0.0, 0.0)
            self._target_stamp = time.monotonic()
            self._deadman = False
            self._halting = False
        self._stop_sender.clear()
        self._sender = threading.Thread(target=self._send_loop, name="scout-can-tx", daemon=True)
        self._sender.start()
        log.info("scout on %s: CAN command mode, sending motion commands at %.0f Hz",
                 self.channel, 1.0 / self.period)
        self._event("enabled")

    def clamp(self, linear: float, angular: float) -> tuple[float, float]:
        """The command that will be sent for (linear, angular), in m/s and rad/s."""
        return p.decode_motion_command(
            p.encode_motion_command(linear, angular, self.max_linear, self.max_angular))

    def command(self, linear: float, angular: float) -> tuple[float, float]:
        """Set the velocity the sender sends; returns it as clamped and quantised.

        Must be called again within ``command_timeout_s`` or the sender falls back to zero.
        """
        if not (math.isfinite(linear) and math.isfinite(angular)):
            raise ValueError(f"motion command ({linear}, {angular}) is not finite")
        clamped = self.clamp(linear, angular)
        with self._cond:
            if self._fault is None and (self._sender is None or not self._sender.is_alive()):
                raise ScoutError("the robot is not in CAN command mode; call enable() "
                                 "(World.reset()) before commanding motion")
            self._latch(self._fault_now(time.monotonic()))
            if self._fault is not None:
                raise DriveRefused(self._fault)
            self._target = clamped
            self._target_stamp = time.monotonic()
            if self._deadman:
                self._deadman = False
                self._event("commands resumed")
        return clamped

    def stop(self) -> None:
        """Command zero velocity (the sender keeps running)."""
        with self._cond:
            self._target = (0.0, 0.0)
            self._target_stamp = time.monotonic()

    def halt(self, zero_frames: int = 3) -> None:
        """Send zero velocity (``zero_frames`` frames), then stop sending. Idempotent."""
        sender = self._sender
        if sender is None:
            return
        with self._cond:
            self._halting = True
            self._zeros_sent = 0
            # the sender sends only zeros from now on; wait until the robot has heard some
            self._cond.wait_for(lambda: self._zeros_sent >= zero_frames or not sender.is_alive(),
                                timeout=max(0.2, 3 * zero_frames * self.period))
        self._stop_sender.set()
        if sender is not threading.current_thread():
            sender.join(timeout=1.0)
        self._sender = None
        log.info("scout on %s: stopped, no longer sending motion commands", self.channel)
        self._event("halted")

    def reset_odometry(self) -> None:
        with self._cond:
            self._odometry.reset()

    @property
    def pose(self) -> tuple[float, float, float]:
        """Wheel-odometry pose (x m, y m, yaw rad) since the last reset."""
        with self._cond:
            return self._odometry.pose

    def status(self) -> ScoutStatus:
        now = time.monotonic()
        with self._cond:
            age = None if self._system_stamp is None else now - self._system_stamp
            return ScoutStatus(self._protocol, self._system, self._motion, age,
                               self._odometry.pose, self.enabled, self._fault)

    def close(self) -> None:
        """Zero velocity, stop sending, stop receiving, shut the bus down. Idempotent."""
        if self._closed:
            return
        try:
            self.halt()
        finally:
            self._closed = True
            _open_drivers.discard(self)
            self._stop_receiver.set()
            if self._receiver is not threading.current_thread():
                self._receiver.join(timeout=1.0)
            try:
                self._bus.shutdown()
            finally:
                self._event("closed")
                self._close_log()

    def __enter__(self) -> ScoutCanDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- enabling --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ScoutError("the CAN driver is closed; build a new world")

    def _wait_for_protocol(self) -> None:
        with self._cond:
            self._cond.wait_for(
                lambda: self._protocol == 1 or (self._protocol == 2 and self._system is not None),
                timeout=self.connect_timeout_s)
            protocol, system = self._protocol, self._system
        if protocol == 1:
            raise DriveRefused(
                f"the robot on {self.channel} speaks CAN protocol version 1 (it sends 0x151; "
                "older firmware); scaleframe supports version 2 only: update the robot's "
                "firmware (see the vendor manual)")
        if protocol is None and system is None:
            raise ScoutError(
                f"no frames from the robot on {self.channel} ({self.interface}) within "
                f"{self.connect_timeout_s:g} s: check that it is powered on, the CAN cable, and "
                f"`{BRING_UP_HINT.format(channel=self.channel)}`")
        if protocol is None or system is None:
            missing = "0x221/0x241 motion frames" if protocol is None else "0x211 system state"
            raise ScoutError(
                f"the robot on {self.channel} sends no {missing} within "
                f"{self.connect_timeout_s:g} s: not a Scout mini speaking CAN protocol version 2")

    def _enter_command_mode(self) -> None:
        deadline = time.monotonic() + self.connect_timeout_s
        request = p.encode_control_mode(p.MODE_CAN)
        while True:
            with self._cond:
                seen = self._system_count
            self._send(p.CONTROL_MODE_COMMAND, request)
            # the robot answers in its next 0x211 (100 ms); ask again if it did not switch
            with self._cond:
                self._cond.wait_for(lambda: self._system_count > seen,  # noqa: B023
                                    timeout=max(0.0, min(0.15, deadline - time.monotonic())))
                system = self._system
                fresh = self._system_count > seen
            if fresh and system is not None and system.control_mode == p.MODE_CAN:
                return
            if time.monotonic() >= deadline:
                mode = system.control_mode_name if system is not None else "unknown"
                raise ScoutError(
                    f"the robot on {self.channel} did not enter CAN command mode within "
                    f"{self.connect_timeout_s:g} s of the 0x421 request (it reports control mode "
                    f"'{mode}'): {REMOTE_HINT}")

    # -- faults ----------------------------------------------------------------------------

    def _refusal(self, system: p.SystemState | None, ignore_mode: bool) -> str | None:
        # Called with the lock held; the first applicable reason, most severe first.
        if system is None:
            return None
        if system.vehicle_state == p.VEHICLE_ESTOP:
            return ("the robot is in emergency stop: release the e-stop, then reset the world "
                    "to drive again")
        if system.vehicle_state != p.VEHICLE_NORMAL:
            return (f"the robot reports vehicle state '{system.vehicle_state_name}' (errors: "
                    f"{p.describe_errors(system.error_code)}): clear the fault (see the vendor "
                    "manual), then reset the world")
        errors = system.error_code & ~self.tolerated_error_bits
        if errors:
            return (f"the robot reports error bits 0x{errors:04x} ({p.describe_errors(errors)}): "
                    "fix the fault, then reset the world (or tolerate the bits with "
                    "world.tolerated_error_bits)")
        if not ignore_mode and system.control_mode != p.MODE_CAN:
            if system.control_mode == p.MODE_REMOTE:
                return ("the remote control has taken over (control mode 'remote control' has "
                        f"priority over CAN): {REMOTE_HINT}, then reset the world")
            return (f"the robot left CAN command mode (control mode "
                    f"'{system.control_mode_name}'): {REMOTE_HINT}, then reset the world")
        return None

    def _fault_now(self, now: float) -> str | None:
        # Called with the lock held, only while enabled.
        if self._system_stamp is not None and now - self._system_stamp > self.status_timeout_s:
            return (f"no system state (0x211) from the robot for "
                    f"{now - self._system_stamp:.2f} s on {self.channel}: the CAN bus is down or "
                    "the robot is off")
        return self._refusal(self._system, ignore_mode=False)

    def _latch(self, reason: str | None) -> None:
        # Called with the lock held.
        if reason is not None and self._fault is None:
            self._fault = reason
            log.error("scout on %s: robot stopped: %s", self.channel, reason)
            self._event("fault", reason=reason)

    # -- threads ---------------------------------------------------------------------------

    def _send_loop(self) -> None:
        next_tick = time.monotonic()
        while not self._stop_sender.is_set():
            now = time.monotonic()
            with self._cond:
                self._latch(self._fault_now(now))
                linear, angular = self._target
                if self._halting or self._fault is not None:
                    linear = angular = 0.0
                elif now - self._target_stamp > self.command_timeout_s - self.period:
                    # one tick early, so that the zero is on the wire by command_timeout_s
                    if not self._deadman:
                        self._deadman = True
                        log.warning("scout on %s: no command for %.0f ms, sending zero velocity",
                                    self.channel, 1000 * (now - self._target_stamp))
                        self._event("dead-man zero", silent_s=round(now - self._target_stamp, 4))
                    linear = angular = 0.0
            data = p.encode_motion_command(linear, angular, self.max_linear, self.max_angular)
            self._send(p.MOTION_COMMAND, data)
            with self._cond:
                if data == p.encode_motion_command(0.0, 0.0):
                    self._zeros_sent += 1
                self._cond.notify_all()
            next_tick += self.period
            delay = next_tick - time.monotonic()
            if delay < -self.period:
                next_tick = time.monotonic()  # fell behind (a stall): resume, never burst
                delay = 0.0
            self._stop_sender.wait(max(0.0, delay))

    def _receive_loop(self) -> None:
        can_error = self._can.CanError
        while not self._stop_receiver.is_set():
            try:
                msg = self._bus.recv(timeout=0.05)
            except can_error as exc:
                # a lost bus shows up as silence; the sender's status timeout latches the fault
                log.warning("scout on %s: CAN receive failed: %s", self.channel, exc)
                self._stop_receiver.wait(0.05)
                continue
            if msg is None or msg.is_extended_id or msg.is_error_frame:
                continue
            self._handle(msg.arbitration_id, bytes(msg.data))

    def _handle(self, can_id: int, data: bytes) -> None:
        decoded: dict[str, Any] = {}
        with self._cond:
            if self._protocol is None:
                if can_id in p.V2_MARKERS:
                    self._protocol = 2
                    self._event("protocol", version=2)
                elif can_id in p.V1_MARKERS:
                    self._protocol = 1
                    self._event("protocol", version=1)
            try:
                if can_id == p.SYSTEM_STATE:
                    system = p.decode_system_state(data)
                    self._system, self._system_stamp = system, time.monotonic()
                    self._system_count += 1
                    decoded = {"state": system.vehicle_state, "mode": system.control_mode,
                               "voltage": round(system.voltage, 1), "errors": system.error_code}
                elif can_id == p.MOTION_STATE:
                    self._motion = p.decode_motion_state(data)
                    decoded = {"linear": self._motion.linear, "angular": self._motion.angular}
                elif can_id == p.WHEEL_ODOMETRY:
                    odo = p.decode_wheel_odometry(data)
                    self._odometry.update(odo.left_mm, odo.right_mm)
                    decoded = {"left_mm": odo.left_mm, "right_mm": odo.right_mm}
            except Exception as exc:  # noqa: BLE001 - a short frame must not kill the receiver
                decoded = {"decode_error": str(exc)}
            self._cond.notify_all()
        self._log_frame("rx", can_id, data, decoded)

    def _send(self, can_id: int, data: bytes) -> None:
        msg = self._can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        with self._send_lock:
            try:
                self._bus.send(msg, timeout=self.period)
            except self._can.CanError as exc:
                log.warning("scout on %s: sending 0x%03x failed: %s", self.channel, can_id, exc)
                self._event("send failed", id=f"0x{can_id:03x}", error=str(exc))
                return
        decoded: dict[str, Any] = {}
        if can_id == p.MOTION_COMMAND:
            linear, angular = p.decode_motion_command(data)
            decoded = {"linear": linear, "angular": angular}
        elif can_id == p.CONTROL_MODE_COMMAND:
            decoded = {"mode": data[0]}
        self._log_frame("tx", can_id, data, decoded)

    # -- logging ---------------------------------------------------------------------------

    def _log_frame(self, direction: str, can_id: int, data: bytes, decoded: dict[str, Any]
                   ) -> None:
        if log.isEnabledFor(logging.DEBUG):
            log.debug("%s 0x%03x %s %s", direction, can_id, data.hex(" "), decoded)
        if self._frame_log is not None:
            self._frame_log.write({"dir": direction, "id": f"0x{can_id:03x}",
                                   "data": data.hex(), **decoded})

    def _event(self, event: str, **fields: Any) -> None:
        if self._frame_log is not None:
            self._frame_log.write({"event": event, **fields})

    def _close_log(self) -> None:
        if self._frame_log is not None:
            self._frame_log.close()
