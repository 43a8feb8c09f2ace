"""The bus side of the Scout mini's CAN link: receiver, 50 Hz sender with a dead-man, faults.

A :class:`CanLink` owns an opened python-can bus and runs wherever that bus lives: inside the
sender process (:mod:`~scaleframe_worlds.scout_real.sender_process`, the default for a real
robot) or, in thread mode, inside the caller's own process. :class:`ScoutCanDriver
<scaleframe_worlds.scout_real.can_driver.ScoutCanDriver>` is the caller's view of either.

Two threads:

- the *receiver* reads every frame, decodes 0x211 (system state), 0x221 (motion state) and 0x311
  (wheel odometry), detects the protocol version and keeps the latest of each, with the
  ``time.monotonic()`` it came at;
- the *sender* (only while enabled) sends 0x111 every 20 ms: the last command while commands keep
  coming, zero once none has come for ``command_timeout_s`` (the dead-man, 200 ms). The sender
  wakes at that deadline instead of waiting for its next tick, and a zero after motion goes out
  at once, so the zero is on the wire about 200 ms after the last command, 50 ms inside the 250 ms
  it must be (the robot's own timeout, 500 ms, is the second line). A command carries the
  ``time.monotonic()`` of the caller that made it; CLOCK_MONOTONIC is one clock for every
  process on a Linux machine, so a command that took long to arrive counts from when it was made.

Any fault seen while enabled is latched: e-stop, the remote taking over, error bits, and frames
that stop coming (0x211, 0x221 or 0x311 older than ``status_timeout_s``, 0.5 s: CAN silence, or a
frozen speed or pose). The sender then sends zero and :meth:`CanLink.command` raises
:class:`DriveRefused` naming the fault, until :meth:`CanLink.enable` is called again.

Every frame sent and received is logged through python logging (DEBUG) and, when a log path is
given, as one JSON line per frame.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO

from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.odometry import DifferentialDriveOdometry

from scaleframe.errors import ConfigError, ScaleframeError

log = logging.getLogger("scaleframe.scout_real.can")

BRING_UP_HINT = "ip link set {channel} up type can bitrate 500000"
REMOTE_HINT = "set the remote's control-mode switch to command mode (see the vendor manual)"
FRAME_HINT = ("check the CAN adapter's error counters (`ip -details -statistics link show {channel}`), "
              "that no receive filter drops these frames, and the robot's firmware (it sends 0x221 "
              "and 0x311 every 20 ms)")
ZERO = p.encode_motion_command(0.0, 0.0)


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


def open_can_bus(channel: str, interface: str) -> Any:
    """``can.Bus(channel, interface)``, or a ScoutError that says how to bring the channel up."""
    can = import_can()
    try:
        return can.Bus(channel=channel, interface=interface)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ScoutError(
            f"cannot open CAN channel {channel!r} ({interface}): {exc}; on the robot "
            f"bring it up with `{BRING_UP_HINT.format(channel=channel)}`") from None


@dataclass(frozen=True)
class BusFactory:
    """How to open the bus, as a picklable recipe: ``function(*args, **kwargs)``.

    In process mode it is called inside the sender process, so ``function`` must be importable
    by name there (a module-level function); the default is :func:`open_can_bus`.
    """

    function: Callable[..., Any]
    args: tuple[Any, ...] = ()
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __call__(self) -> Any:
        return self.function(*self.args, **self.kwargs)


@dataclass(frozen=True)
class LinkSettings:
    """What a :class:`CanLink` needs to know; picklable, so it travels to the sender process."""

    channel: str = "can0"
    interface: str = "socketcan"
    max_linear: float = p.ROBOT_MAX_LINEAR
    max_angular: float = p.ROBOT_MAX_ANGULAR
    track_width: float = 0.42
    send_rate_hz: float = 50.0
    command_timeout_s: float = 0.2
    status_timeout_s: float = 0.5
    connect_timeout_s: float = 1.0
    tolerated_error_bits: int = 0
    log_path: str | None = None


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
    motion_age_s: float | None = None  # seconds since the last 0x221
    odometry_age_s: float | None = None  # seconds since the last 0x311


class FrameLog:
    """One JSON object per line: every frame (``tx``/``rx``) and every link event."""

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


def _age(now: float, stamp: float | None) -> float | None:
    return None if stamp is None else now - stamp


class CanLink:
    """Command mode, the 50 Hz sender and its dead-man, status and odometry on an opened bus.

    The bus is shut down on :meth:`close`. Public methods are safe to call from any thread;
    :meth:`emergency_halt` also from a signal handler.
    """

    def __init__(self, bus: Any, settings: LinkSettings) -> None:
        self.settings = s = settings
        self.channel = s.channel
        self.max_linear = min(s.max_linear, p.ROBOT_MAX_LINEAR)
        self.max_angular = min(s.max_angular, p.ROBOT_MAX_ANGULAR)
        self.period = 1.0 / s.send_rate_hz
        self.command_timeout_s = s.command_timeout_s
        self.status_timeout_s = s.status_timeout_s
        self.connect_timeout_s = s.connect_timeout_s
        self._can = import_can()
        self._bus = bus
        self._frame_log = FrameLog(s.log_path) if s.log_path is not None else None

        # Everything below is shared between the threads and guarded by _cond's lock.
        self._cond = threading.Condition()
        self._protocol: int | None = None
        self._rx_stamp: float | None = None  # time.monotonic() of the last frame of any kind
        # the last version-1 frame (0x151) heard on a bus that spoke version 2 first
        self._v1_stamp: float | None = None
        self._system: p.SystemState | None = None
        self._system_count = 0  # 0x211 frames received, to wait for a fresh one
        self._system_stamp: float | None = None
        self._motion: p.MotionState | None = None
        self._motion_stamp: float | None = None
        self._odometry = DifferentialDriveOdometry(s.track_width)
        self._odometry_stamp: float | None = None
        self._target = (0.0, 0.0)
        self._target_stamp = 0.0  # the caller's time.monotonic() when it commanded _target
        self._deadman = False
        self._fault: str | None = None
        self._halting = False  # written without the lock by emergency_halt: a plain flag
        self._zeros_sent = 0
        self._last_sent_zero = True  # the robot starts stopped

        self._send_lock = threading.Lock()  # the sender thread and the caller both send
        self._wake = threading.Event()  # wakes the sender early: halt, stop
        self._stop_receiver = threading.Event()
        self._stop_sender = threading.Event()
        self._sender: threading.Thread | None = None
        self._closed = False
        self._receiver = threading.Thread(target=self._receive_loop, name="scout-can-rx",
                                          daemon=True)
        self._receiver.start()
        self._event("open", channel=s.channel, interface=s.interface)

    # -- what the driver calls --------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """True while the sender runs and no fault is latched."""
        sender = self._sender
        return sender is not None and sender.is_alive() and not self._halting and self._fault is None

    def enable(self) -> None:
        """Wait for fresh frames, enter CAN command mode (0x421), check faults, start sending.

        Raises :class:`DriveRefused` (v1 firmware, e-stop, error bits, remote control) or
        :class:`ScoutError` (no fresh frames, no answer to 0x421). Safe to call again after a fault.
        """
        self._check_open()
        self.halt()
        with self._cond:
            self._fault = None
        self._wait_for_robot()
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
        return p.sent_command(linear, angular, self.max_linear, self.max_angular)

    def command(self, linear: float, angular: float, stamp: float | None = None) -> tuple[float, float]:
        """Set the velocity the sender sends; returns it as clamped and quantised.

        ``stamp`` is the caller's ``time.monotonic()`` when it commanded (default: now); the
        dead-man counts from it.
        """
        if not (math.isfinite(linear) and math.isfinite(angular)):
            raise ValueError(f"motion command ({linear}, {angular}) is not finite")
        clamped = self.clamp(linear, angular)
        now = time.monotonic()
        stamp = now if stamp is None else min(stamp, now)
        with self._cond:
            sender = self._sender
            if self._fault is None and (sender is None or not sender.is_alive() or self._halting):
                raise ScoutError("the robot is not in CAN command mode; call enable() "
                                 "(World.reset()) before commanding motion")
            self._latch(self._fault_now(now))
            if self._fault is not None:
                raise DriveRefused(self._fault)
            self._target = clamped
            self._target_stamp = stamp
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
            start = self._zeros_sent
            self._wake.set()
            # the sender sends only zeros from now on; wait until the robot has heard some
            self._cond.wait_for(
                lambda: self._zeros_sent - start >= zero_frames or not sender.is_alive(),
                timeout=max(0.2, 3 * zero_frames * self.period))
        self._stop_sender.set()
        self._wake.set()
        if sender is not threading.current_thread():
            sender.join(timeout=1.0)
        self._sender = None
        log.info("scout on %s: stopped, no longer sending motion commands", self.channel)
        self._event("halted")

    def emergency_halt(self, zero_frames: int = 3, timeout_s: float = 0.3) -> bool:
        """Zero, then stop sending, without taking a lock: safe in a signal handler.

        Returns whether ``zero_frames`` zeros went out within ``timeout_s``. :meth:`halt` and
        :meth:`close` still finish the job (join the sender) afterwards.
        """
        sender = self._sender
        if sender is None or not sender.is_alive():
            return True
        start = self._zeros_sent
        self._halting = True
        self._wake.set()
        deadline = time.monotonic() + timeout_s
        while self._zeros_sent - start < zero_frames and sender.is_alive() and time.monotonic() < deadline:
            time.sleep(0.002)
        self._stop_sender.set()
        self._wake.set()
        return self._zeros_sent - start >= zero_frames

    def note(self, event: str, **fields: Any) -> None:
        """Write an event into the frame log (not from a signal handler: the log takes a lock)."""
        self._event(event, **fields)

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
            return ScoutStatus(
                protocol=self._protocol, system=self._system, motion=self._motion,
                status_age_s=_age(now, self._system_stamp), pose=self._odometry.pose,
                enabled=self.enabled, fault=self._fault,
                motion_age_s=_age(now, self._motion_stamp),
                odometry_age_s=_age(now, self._odometry_stamp))

    def close(self) -> None:
        """Zero velocity, stop sending, stop receiving, shut the bus down. Idempotent."""
        if self._closed:
            return
        try:
            self.halt()
        finally:
            self._closed = True
            self._stop_receiver.set()
            if self._receiver is not threading.current_thread():
                self._receiver.join(timeout=1.0)
            try:
                self._bus.shutdown()
            finally:
                self._event("closed")
                if self._frame_log is not None:
                    self._frame_log.close()

    # -- enabling --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ScoutError("the CAN driver is closed; build a new world")

    def _wait_for_robot(self) -> None:
        # Only frames that come after this call count: the latest 0x211 may be from before the
        # robot went silent, and must not be trusted now.
        start = time.monotonic()

        def fresh(stamp: float | None) -> bool:
            return stamp is not None and stamp >= start

        with self._cond:
            seen = self._system_count
            self._cond.wait_for(
                lambda: self._protocol == 1 or (
                    self._protocol == 2 and self._system_count > seen
                    and fresh(self._motion_stamp) and fresh(self._odometry_stamp)),
                timeout=self.connect_timeout_s)
            protocol, last_rx = self._protocol, self._rx_stamp
            missing = [name for name, ok in (("system state (0x211)", self._system_count > seen),
                                             ("motion state (0x221)", fresh(self._motion_stamp)),
                                             ("odometry (0x311)", fresh(self._odometry_stamp)))
                       if not ok]
        where, within = f"the robot on {self.channel}", f"within {self.connect_timeout_s:g} s"
        bring_up = BRING_UP_HINT.format(channel=self.channel)
        if protocol == 1:
            raise DriveRefused(
                f"{where} speaks CAN protocol version 1 (it sends 0x151; older firmware); "
                "scaleframe supports version 2 only: update the robot's firmware (see the vendor "
                "manual)")
        with self._cond:
            mixed = self._v1_stamp is not None and self._v1_stamp >= start
        if mixed:
            raise DriveRefused(self._mixed_protocols())
        if not missing:
            return
        if last_rx is None:
            raise ScoutError(
                f"no frames from the robot on {self.channel} ({self.settings.interface}) {within}: "
                f"check that it is powered on, the CAN cable, and `{bring_up}`")
        if not fresh(last_rx):
            raise ScoutError(
                f"no frames from the robot on {self.channel} for {time.monotonic() - last_rx:.1f} s "
                f"(it has gone silent): check that it is powered on, the CAN cable, and `{bring_up}`")
        if protocol is None:
            raise ScoutError(
                f"{where} sends no 0x221/0x241 motion frames {within}: not a Scout mini speaking "
                "CAN protocol version 2")
        raise ScoutError(f"{where} sends no {' and no '.join(missing)} {within}: "
                         + FRAME_HINT.format(channel=self.channel))

    def _enter_command_mode(self) -> None:
        start = time.monotonic()
        deadline = start + self.connect_timeout_s
        request = p.encode_control_mode(p.MODE_CAN)
        answered = False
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
            answered = answered or fresh
            if fresh and system is not None and system.control_mode == p.MODE_CAN:
                return
            if time.monotonic() >= deadline:
                if not answered:
                    raise ScoutError(
                        f"no system state (0x211) from the robot on {self.channel} for "
                        f"{time.monotonic() - start:.1f} s after the 0x421 request: the CAN bus is "
                        f"down or the robot is off; check `{BRING_UP_HINT.format(channel=self.channel)}`")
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
        errors = system.error_code & ~self.settings.tolerated_error_bits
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

    def _mixed_protocols(self) -> str:
        return (f"a CAN protocol version 1 frame (0x151, older firmware) came on {self.channel} among the "
                "robot's version 2 frames: another device or a second robot shares the bus, or the "
                f"robot's firmware was changed; stopped: check the bus (`candump {self.channel}`), "
                "then reset the world")

    def _fault_now(self, now: float) -> str | None:
        # Called with the lock held, only while enabled (enable saw every frame fresh).
        limit = self.status_timeout_s
        if self._system_stamp is not None and now - self._system_stamp > limit:
            return (f"no system state (0x211) from the robot for "
                    f"{now - self._system_stamp:.2f} s on {self.channel}: the CAN bus is down or "
                    "the robot is off")
        stale = [f"{name} (0x{can_id:03x}) has not come for {now - stamp:.1f} s"
                 for name, can_id, stamp in (("motion state", p.MOTION_STATE, self._motion_stamp),
                                             ("odometry", p.WHEEL_ODOMETRY, self._odometry_stamp))
                 if stamp is not None and now - stamp > limit]
        if stale:
            # 0x211 still comes, so the bus is up: the speed or the pose would silently freeze
            return (f"{' and '.join(stale)} on {self.channel} while system state (0x211) still "
                    f"comes: {FRAME_HINT.format(channel=self.channel)}")
        return self._refusal(self._system, ignore_mode=False)

    def _latch(self, reason: str | None) -> None:
        # Called with the lock held.
        if reason is not None and self._fault is None:
            self._fault = reason
            log.error("scout on %s: robot stopped: %s", self.channel, reason)
            self._event("fault", reason=reason)

    # -- threads ---------------------------------------------------------------------------

    def _frame_command(self, now: float) -> tuple[float, float]:
        # Called with the lock held: what the sender sends now.
        self._latch(self._fault_now(now))
        if self._halting or self._fault is not None or self._target == (0.0, 0.0):
            return (0.0, 0.0)
        silent = now - self._target_stamp
        if silent >= self.command_timeout_s:
            if not self._deadman:
                self._deadman = True
                log.warning("scout on %s: no command for %.0f ms, sending zero velocity",
                            self.channel, 1000 * silent)
                self._event("dead-man zero", silent_s=round(silent, 4))
            return (0.0, 0.0)
        return self._target

    def _deadman_deadline(self) -> float:
        # Called with the lock held: when the dead-man fires if no command comes first.
        if self._halting or self._fault is not None or self._deadman or self._target == (0.0, 0.0):
            return math.inf
        return self._target_stamp + self.command_timeout_s

    def _send_loop(self) -> None:
        next_tick = time.monotonic()
        while not self._stop_sender.is_set():
            self._wake.clear()
            now = time.monotonic()
            with self._cond:
                linear, angular = self._frame_command(now)
            data = p.encode_motion_command(linear, angular, self.max_linear, self.max_angular)
            on_tick = now >= next_tick
            # a zero after motion (dead-man, halt, fault) goes out at once, not on the next tick
            if on_tick or (data == ZERO and not self._last_sent_zero):
                self._send(p.MOTION_COMMAND, data)
                with self._cond:
                    self._last_sent_zero = data == ZERO
                    self._zeros_sent += data == ZERO
                    self._cond.notify_all()
            if on_tick:
                next_tick += self.period
                if next_tick <= time.monotonic() - self.period:
                    next_tick = time.monotonic()  # fell behind (a stall): resume, never burst
            with self._cond:
                wake_at = min(next_tick, self._deadman_deadline())
            delay = wake_at - time.monotonic()
            if delay > 0:
                self._wake.wait(delay)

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
        now = time.monotonic()
        with self._cond:
            self._rx_stamp = now
            if self._protocol is None:
                if can_id in p.V2_MARKERS:
                    self._protocol = 2
                    self._event("protocol", version=2)
                elif can_id in p.V1_MARKERS:
                    self._protocol = 1
                    self._event("protocol", version=1)
            elif self._protocol == 2 and can_id in p.V1_MARKERS:
                # the frames can no longer be trusted to be this robot's: refused mid-drive at once
                self._v1_stamp = now
                self._event("protocol", version=1, among="version 2")
                sender = self._sender
                if sender is not None and sender.is_alive():
                    self._latch(self._mixed_protocols())
            try:
                if can_id == p.SYSTEM_STATE:
                    system = p.decode_system_state(data)
                    self._system, self._system_stamp = system, now
                    self._system_count += 1
                    decoded = {"state": system.vehicle_state, "mode": system.control_mode,
                               "voltage": round(system.voltage, 1), "errors": system.error_code}
                elif can_id == p.MOTION_STATE:
                    self._motion, self._motion_stamp = p.decode_motion_state(data), now
                    decoded = {"linear": self._motion.linear, "angular": self._motion.angular}
                elif can_id == p.WHEEL_ODOMETRY:
                    odo = p.decode_wheel_odometry(data)
                    self._odometry.update(odo.left_mm, odo.right_mm)
                    self._odometry_stamp = now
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
