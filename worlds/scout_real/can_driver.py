"""The CAN driver of the Scout mini: command mode, a 50 Hz motion sender, status and odometry.

:class:`ScoutCanDriver` is what the world and teleoperation call. The work is done by a
:class:`~scaleframe_worlds.scout_real.can_link.CanLink` (receiver thread, 50 Hz sender thread,
dead-man, faults, odometry), which runs in one of two places:

- **process mode** (the default, and what a real robot on socketcan gets): in a small sender
  process of its own (:mod:`~scaleframe_worlds.scout_real.sender_process`) that owns the bus.
  The 50 Hz stream and the dead-man do not depend on the caller's interpreter: a caller stuck in
  a C call that holds its GIL, stopped, or killed (SIGKILL included) gets zero velocity on the
  wire within 250 ms of its last command, and the stream goes on. ``bus_factory`` (a picklable
  :class:`~scaleframe_worlds.scout_real.can_link.BusFactory`) says how the child opens the bus;
  by default ``can.Bus(channel, interface)``.
- **thread mode**: in the caller's process, on ``bus`` (an already opened python-can bus) or on
  the ``virtual`` interface without a factory (python-can's virtual buses only connect buses in
  one process, so a child's bus would hear nobody). It exists for that alone: tests on a virtual
  bus, and decoding a bus someone else drives. It is not safe on a robot: its receiver and
  50 Hz sender are threads under the caller's GIL, so a caller stuck in a C call that holds the
  GIL sends nothing at all (measured: no frame for 1.6-1.8 s), a busy thread beside them drops
  the stream to about 45 Hz (the robot needs 50), and then only the robot's own 500 ms timeout
  stops it. It is therefore never chosen for a real interface: ``sender="thread"`` with any
  interface but ``virtual`` is refused unless an opened ``bus`` is given, whose owner takes that
  risk knowingly.

The dead-man: the sender sends the last command while commands keep coming and zero once none
has come for ``command_timeout_s`` (200 ms, counted from the caller's ``time.monotonic()`` when
it commanded). It wakes at that deadline rather than on its next 20 ms tick, so the zero is on
the wire about 200 ms after the last command: 50 ms of margin inside the 250 ms it must keep.

Faults seen while enabled are latched: e-stop, the remote taking over, error bits, and any of
0x211 (system state), 0x221 (motion state) or 0x311 (odometry) older than ``status_timeout_s``
(0.5 s). The sender sends zero, :meth:`ScoutCanDriver.command` raises :class:`DriveRefused`
naming the fault (the frame and its age, and what to check), :meth:`ScoutCanDriver.status`
reports each frame's age; :meth:`ScoutCanDriver.enable` (``World.reset()``) trusts only frames
that come after it is called, so a silent robot is refused in one line.

Signals: a driver created in the main thread installs handlers for SIGTERM and SIGHUP (not over
one that is ignored, e.g. by ``nohup``) that send zero and stop every open driver, then chain to
the previous Python handler, or else exit with the conventional status 128 + signal
(``SystemExit``, so ``finally`` blocks and context managers still run); a second signal then
ends the process at once. The previous handlers come back when the last driver is closed. At
interpreter exit every open driver is closed (zero, then silence).

Every frame sent and received is logged through python logging (DEBUG) and, when a log path is
given, as one JSON line per frame (written by whichever process owns the bus).
"""

from __future__ import annotations

import atexit
import logging
import math
import signal
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any, Literal, Protocol
from weakref import WeakSet

from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.can_link import (
    BusFactory,
    CanLink,
    DriveRefused,
    LinkSettings,
    ScoutError,
    ScoutStatus,
    import_can,
    open_can_bus,
)
from scaleframe_worlds.scout_real.sender_process import SenderProcess

# the errors, the status and the bus recipe live with the link; callers import them from here
__all__ = ["BusFactory", "DriveRefused", "ScoutCanDriver", "ScoutError", "ScoutStatus", "import_can", "open_can_bus"]

log = logging.getLogger("scaleframe.scout_real.can")

SenderMode = Literal["process", "thread"]
TERMINATING_SIGNALS = (signal.SIGTERM, signal.SIGHUP)

# Drivers not yet closed; at interpreter exit each is stopped (zero, then silence) instead of its
# threads vanishing mid-command, and a terminating signal stops each first.
_open_drivers: WeakSet[ScoutCanDriver] = WeakSet()
_previous_handlers: dict[int, Any] = {}


@atexit.register
def _close_open_drivers() -> None:
    for driver in list(_open_drivers):
        driver.close()


class _Link(Protocol):
    """What the driver needs of a CanLink, here or in the sender process."""

    @property
    def enabled(self) -> bool: ...
    @property
    def pose(self) -> tuple[float, float, float]: ...
    def enable(self) -> None: ...
    def command(self, linear: float, angular: float, stamp: float | None = None) -> tuple[float, float]: ...
    def stop(self) -> None: ...
    def halt(self, zero_frames: int = 3) -> None: ...
    def emergency_halt(self, zero_frames: int = 3, timeout_s: float = 0.3) -> bool: ...
    def reset_odometry(self) -> None: ...
    def status(self) -> ScoutStatus: ...
    def close(self) -> None: ...


class ScoutCanDriver:
    """Drives a Scout mini (CAN protocol version 2) on one CAN channel.

    ``max_linear`` / ``max_angular`` are the configured maxima; commands are clamped to the
    smaller of these and the robot's limits (3.0 m/s, 2.5235 rad/s). ``track_width`` is the
    effective track of the odometry (see :mod:`scaleframe_worlds.scout_real.odometry`).

    ``sender`` picks where the bus and the 50 Hz sender run (see the module docstring):
    ``"process"`` (outside the caller's GIL) or ``"thread"``; by default ``"thread"`` when
    ``bus`` is given or the interface is ``virtual`` without a ``bus_factory``, else
    ``"process"``. ``bus`` (thread mode only) is an already opened python-can bus; ``bus_factory``
    opens one where the sender runs. Either is shut down on close.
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
        command_timeout_s: float = 0.2,
        status_timeout_s: float = 0.5,
        connect_timeout_s: float = 1.0,
        tolerated_error_bits: int = 0,
        log_path: str | Path | None = None,
        bus: Any = None,
        bus_factory: BusFactory | None = None,
        sender: SenderMode | None = None,
    ) -> None:
        import_can()  # one line that says how to install it, before any process starts
        if sender is None:
            sender = "thread" if bus is not None or (interface == "virtual" and bus_factory is None) \
                else "process"
        if sender not in ("process", "thread"):
            raise ValueError(f"sender must be 'process' or 'thread', got {sender!r}")
        if sender == "thread" and bus is None and interface != "virtual":
            raise ValueError(f"sender='thread' on the {interface!r} interface: the thread mode stops sending while "
                             "the caller holds its GIL and is for virtual buses only; drive a robot with the "
                             "sender process (sender='process', the default)")
        if bus is not None and (sender == "process" or bus_factory is not None):
            raise ValueError("an opened bus= is driven in thread mode only (a process cannot take "
                             "it over); pass bus_factory= to open the bus in the sender process")
        self.channel = channel
        self.interface = interface
        self.mode: SenderMode = sender
        self.max_linear = min(max_linear, p.ROBOT_MAX_LINEAR)
        self.max_angular = min(max_angular, p.ROBOT_MAX_ANGULAR)
        self.command_timeout_s = command_timeout_s
        settings = LinkSettings(
            channel=channel, interface=interface, max_linear=max_linear, max_angular=max_angular,
            track_width=track_width, send_rate_hz=send_rate_hz, command_timeout_s=command_timeout_s,
            status_timeout_s=status_timeout_s, connect_timeout_s=connect_timeout_s,
            tolerated_error_bits=tolerated_error_bits,
            log_path=None if log_path is None else str(log_path))
        factory = bus_factory if bus_factory is not None else BusFactory(open_can_bus, (channel, interface))
        self._link: _Link
        if sender == "process":
            self._link = SenderProcess(settings, factory)
        else:
            self._link = CanLink(bus if bus is not None else factory(), settings)
        self._closed = False
        _open_drivers.add(self)
        _install_signal_handlers()

    # -- public API ------------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """True while the sender runs and no fault is latched."""
        return not self._closed and self._link.enabled

    @property
    def sender_pid(self) -> int | None:
        """The sender process's pid in process mode, None in thread mode."""
        return self._link.pid if isinstance(self._link, SenderProcess) else None

    def enable(self) -> None:
        """Wait for fresh frames, enter CAN command mode (0x421), check faults, start sending.

        Raises :class:`DriveRefused` (v1 firmware, e-stop, error bits, remote control) or
        :class:`ScoutError` (no fresh frames, no answer to 0x421). Safe to call again after a fault.
        """
        self._check_open()
        self._link.enable()

    def clamp(self, linear: float, angular: float) -> tuple[float, float]:
        """The command that will be sent for (linear, angular), in m/s and rad/s."""
        return p.sent_command(linear, angular, self.max_linear, self.max_angular)

    def command(self, linear: float, angular: float) -> tuple[float, float]:
        """Set the velocity the sender sends; returns it as clamped and quantised.

        Must be called again within ``command_timeout_s`` (200 ms) or the sender falls back to
        zero. Raises :class:`DriveRefused` naming a latched fault.
        """
        if not (math.isfinite(linear) and math.isfinite(angular)):
            raise ValueError(f"motion command ({linear}, {angular}) is not finite")
        self._check_open()
        return self._link.command(linear, angular, time.monotonic())

    def stop(self) -> None:
        """Command zero velocity (the sender keeps running)."""
        self._check_open()
        self._link.stop()

    def halt(self, zero_frames: int = 3) -> None:
        """Send zero velocity (``zero_frames`` frames), then stop sending. Idempotent."""
        if not self._closed:
            self._link.halt(zero_frames)

    def reset_odometry(self) -> None:
        self._check_open()
        self._link.reset_odometry()

    @property
    def pose(self) -> tuple[float, float, float]:
        """Wheel-odometry pose (x m, y m, yaw rad) since the last reset."""
        self._check_open()
        return self._link.pose

    def status(self) -> ScoutStatus:
        """What the robot last reported, each frame's age, the pose, and a latched fault."""
        self._check_open()
        return self._link.status()

    def close(self) -> None:
        """Zero velocity, stop sending, stop receiving, shut the bus down. Idempotent."""
        if self._closed:
            return
        try:
            self._link.close()
        finally:
            self._closed = True
            _open_drivers.discard(self)
            if not _open_drivers:
                _restore_signal_handlers()

    def __enter__(self) -> ScoutCanDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ScoutError("the CAN driver is closed; build a new world")

    def _emergency_halt(self) -> None:
        if not self._closed:
            self._link.emergency_halt()


# -- signals -------------------------------------------------------------------------------------


def _install_signal_handlers() -> None:
    if threading.current_thread() is not threading.main_thread():
        return  # signal.signal works only there; a driver built elsewhere relies on atexit
    for signum in TERMINATING_SIGNALS:
        current = signal.getsignal(signum)
        if current is _stop_robots_then_exit or current is signal.SIG_IGN:
            continue  # installed already, or the user asked to survive this signal (nohup)
        _previous_handlers[signum] = current
        signal.signal(signum, _stop_robots_then_exit)


def _restore_signal_handlers() -> None:
    if threading.current_thread() is not threading.main_thread():
        return
    for signum, previous in list(_previous_handlers.items()):
        if signal.getsignal(signum) is _stop_robots_then_exit:
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        del _previous_handlers[signum]


def _stop_robots_then_exit(signum: int, frame: FrameType | None) -> None:
    # Runs in the main thread, possibly in the middle of a driver call: emergency_halt takes no
    # lock and uses no call in progress.
    for driver in list(_open_drivers):
        driver._emergency_halt()
    previous = _previous_handlers.get(signum, signal.SIG_DFL)
    if callable(previous):
        previous(signum, frame)
        return
    signal.signal(signum, signal.SIG_DFL)  # a second signal ends the process at once
    raise SystemExit(128 + signum)
