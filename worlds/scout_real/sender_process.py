"""The sender process: the CAN bus, its receiver and its 50 Hz sender, outside the caller's GIL.

A controller that hangs inside a C call which never releases the GIL stops every thread of its
process; a 50 Hz sender thread there would stop with it and leave the robot driving on its last
command until the robot's own 500 ms timeout. So, by default, :class:`SenderProcess` starts a
small child process (``python -m scaleframe_worlds.scout_real.sender_process``, a fresh
interpreter: it inherits none of the caller's threads or locks, and, unlike multiprocessing's
"spawn", does not re-import the caller's ``__main__``, which for ``scaleframe run`` is the whole
command line with torch) that opens the bus through a picklable :class:`~.can_link.BusFactory` and runs a
:class:`~.can_link.CanLink` there. The two talk over a socket pair:

- *calls*: every :class:`~.can_link.CanLink` method (enable, command, halt, status, ...) is one
  request and one reply; a ``command`` carries the caller's ``time.monotonic()``, the heartbeat
  the child's dead-man counts from (CLOCK_MONOTONIC is system-wide, so the stamps compare);
  exceptions (``DriveRefused`` naming the fault) come back as they were raised;
- an *alarm* socket apart from the calls: one byte asks the child to send zero and stop, one
  byte back says it has. A signal handler in the caller uses it (see ``can_driver``), since it
  may run in the middle of a call;
- the child's log records come back with the replies and are handled by the caller's loggers.

The child zeroes the robot and exits on its own when the caller goes away: end of file on the
call socket (the caller exited or was killed, SIGKILL included), or its parent pid changing. It
ignores SIGINT (Ctrl-C is the caller's to handle; the caller then halts through it) and runs in
its own session, so a terminal's hangup reaches only the caller; SIGTERM or SIGHUP sent to the
child itself zero the robot before it exits. If the child dies nevertheless, the next call raises
:class:`~.can_link.ScoutError` and the robot stops by its own 500 ms timeout.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import pickle
import queue
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any

from scaleframe_worlds.scout_real.can_link import (
    BusFactory,
    CanLink,
    LinkSettings,
    ScoutError,
    ScoutStatus,
)

from scaleframe.errors import ConfigError

log = logging.getLogger("scaleframe.scout_real.can")

START_TIMEOUT_S = 20.0  # a fresh interpreter on a loaded machine; usually 0.2-0.4 s
CALL_TIMEOUT_S = 5.0  # a call the child does not answer in this long means it is stuck
PARENT_POLL_S = 0.1  # how often the child checks that its parent is still the same process


class SenderProcess:
    """The caller's handle on a sender process: :class:`~.can_link.CanLink`'s methods, by call.

    Starting returns once the child has opened the bus and its receiver runs (or raises the
    child's error, e.g. the ScoutError that says how to bring the channel up).
    """

    def __init__(self, settings: LinkSettings, bus_factory: BusFactory) -> None:
        try:
            factory = pickle.dumps(bus_factory)
        except (pickle.PicklingError, AttributeError, TypeError) as exc:
            raise ConfigError(f"the CAN bus factory {bus_factory!r} cannot be sent to the sender "
                              f"process ({exc}): use a module-level function") from None
        self.channel = settings.channel
        self._connect_timeout_s = settings.connect_timeout_s
        calls, calls_child = socket.socketpair()
        alarm, alarm_child = socket.socketpair()
        fds = (calls_child.fileno(), alarm_child.fileno())
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", __name__, *map(str, fds), str(os.getpid())],
                pass_fds=fds, stdin=subprocess.DEVNULL, start_new_session=True)
        finally:
            calls_child.close()
            alarm_child.close()
        self._conn = Connection(calls.detach())
        self._alarm = alarm
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[int, tuple[bool, Any]] = {}
        self._waiting: set[int] = set()
        self._seq = itertools.count(1)
        self._gone: str | None = None
        self._closed = False
        self._reader: threading.Thread | None = None
        try:
            self._conn.send({"sys_path": list(sys.path), "settings": settings,
                             "log_level": log.getEffectiveLevel()})
            self._conn.send_bytes(factory)
            self._await_start()
        except BaseException:
            self._kill()
            self._conn.close()
            self._alarm.close()
            raise
        self._reader = threading.Thread(target=self._read_loop, name="scout-can-calls", daemon=True)
        self._reader.start()

    # -- CanLink's methods, by call ------------------------------------------------------------

    @property
    def pid(self) -> int:
        return self._process.pid

    @property
    def enabled(self) -> bool:
        return self._gone is None and self._call("enabled")

    def enable(self) -> None:
        # the child waits for fresh frames, then for the 0x421 answer: connect_timeout_s each
        self._call("enable", timeout_s=CALL_TIMEOUT_S + 3 * self._connect_timeout_s)

    def command(self, linear: float, angular: float, stamp: float | None = None) -> tuple[float, float]:
        return self._call("command", linear, angular, stamp)

    def stop(self) -> None:
        self._call("stop")

    def halt(self, zero_frames: int = 3) -> None:
        if self._gone is None:
            self._call("halt", zero_frames)

    def reset_odometry(self) -> None:
        self._call("reset_odometry")

    @property
    def pose(self) -> tuple[float, float, float]:
        return self._call("pose")

    def status(self) -> ScoutStatus:
        return self._call("status")

    def emergency_halt(self, zero_frames: int = 3, timeout_s: float = 0.3) -> bool:
        """Zero, then stop sending, through the alarm socket: safe in a signal handler."""
        if self._gone is not None or self._closed:
            return True
        try:
            self._alarm.send(bytes([zero_frames]))
            ready, _, _ = select.select([self._alarm], [], [], timeout_s)
            return bool(ready) and bool(self._alarm.recv(64))
        except OSError:
            return False

    def close(self) -> None:
        """Halt and close the link in the child, then wait for it to exit. Idempotent."""
        if self._closed:
            return
        try:
            if self._gone is None:
                self._call("close")
        except ScoutError as exc:
            log.warning("scout on %s: closing the sender process: %s", self.channel, exc)
        finally:
            self._closed = True
            try:
                self._process.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self._kill()
            if self._reader is not None:
                self._reader.join(timeout=1.0)
            self._conn.close()
            self._alarm.close()

    # -- calls ---------------------------------------------------------------------------------

    def _call(self, method: str, *args: Any, timeout_s: float = CALL_TIMEOUT_S) -> Any:
        seq = next(self._seq)
        with self._cond:
            if self._gone is not None:
                raise ScoutError(self._gone)
            self._waiting.add(seq)
        try:
            try:
                with self._send_lock:
                    self._conn.send(("call", seq, method, args))
            except OSError:
                self._mark_gone()
            with self._cond:
                self._cond.wait_for(lambda: seq in self._replies or self._gone is not None, timeout_s)
                if seq not in self._replies:
                    if self._gone is not None:
                        raise ScoutError(self._gone)
                    raise ScoutError(f"the CAN sender process (pid {self.pid}) did not answer "
                                     f"{method}() within {timeout_s:g} s")
                ok, value = self._replies.pop(seq)
        finally:
            with self._cond:
                self._waiting.discard(seq)
                self._replies.pop(seq, None)
        if not ok:
            raise value
        return value

    def _await_start(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            left = deadline - time.monotonic()
            try:
                if left <= 0 or not self._conn.poll(left):
                    raise ScoutError(f"the CAN sender process did not start within "
                                     f"{START_TIMEOUT_S:g} s")
                message = self._conn.recv()
            except (EOFError, OSError):
                raise ScoutError(f"the CAN sender process exited while starting (status "
                                 f"{self._process.wait()}); its error is above") from None
            if message[0] == "log":
                _handle_record(message[1])
            elif message[0] == "failed":
                raise message[1]
            elif message[0] == "ready":
                return

    def _read_loop(self) -> None:
        try:
            while True:
                message = self._conn.recv()
                if message[0] == "reply":
                    _, seq, ok, value = message
                    with self._cond:
                        if seq in self._waiting:  # nobody waits for a reply its caller gave up on
                            self._replies[seq] = (ok, value)
                            self._cond.notify_all()
                elif message[0] == "log":
                    _handle_record(message[1])
        except (EOFError, OSError):
            pass
        except Exception as exc:  # noqa: BLE001 - a torn message: the child was cut off mid-send
            log.error("scout on %s: unreadable message from the sender process: %s", self.channel, exc)
        finally:
            self._mark_gone()

    def _mark_gone(self) -> None:
        try:
            code: int | None = self._process.wait(timeout=0.2)
        except subprocess.TimeoutExpired:
            code = None
        with self._cond:
            if self._gone is None:
                status = "still running" if code is None else f"status {code}"
                self._gone = (f"the CAN sender process (pid {self.pid}) has exited ({status}); the "
                              "robot stops by its own 500 ms timeout: build a new world")
            self._cond.notify_all()

    def _kill(self) -> None:
        if self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        self._mark_gone()


def _handle_record(fields: dict[str, Any]) -> None:
    record = logging.makeLogRecord(fields)
    logging.getLogger(record.name).handle(record)


# -- the child ---------------------------------------------------------------------------------


class _Outbox:
    """Messages to the caller from several threads; the 50 Hz sender never waits on it."""

    def __init__(self, conn: Connection) -> None:
        self._conn = conn
        self._lock = threading.Lock()
        self._records: queue.Queue[dict[str, Any] | None] = queue.Queue(maxsize=1000)
        self._forwarder = threading.Thread(target=self._forward, name="scout-can-log", daemon=True)
        self._forwarder.start()

    def send(self, message: tuple[Any, ...]) -> None:
        with self._lock:
            self._conn.send(message)

    def record(self, fields: dict[str, Any]) -> None:
        with contextlib.suppress(queue.Full):  # a caller that does not read loses log records
            self._records.put_nowait(fields)

    def flush(self, timeout_s: float = 0.5) -> None:
        with contextlib.suppress(queue.Full):
            self._records.put(None, timeout=timeout_s)
        self._forwarder.join(timeout=timeout_s)

    def _forward(self) -> None:
        while (fields := self._records.get()) is not None:
            try:
                self.send(("log", fields))
            except OSError:
                return


class _ForwardingHandler(logging.Handler):
    def __init__(self, outbox: _Outbox) -> None:
        super().__init__()
        self._outbox = outbox

    def emit(self, record: logging.LogRecord) -> None:
        fields = dict(record.__dict__)
        fields.update(msg=record.getMessage(), args=None, exc_info=None, exc_text=None,
                      stack_info=None, processName="scout-can-sender")
        if record.exc_info:
            fields["msg"] += "\n" + logging.Formatter().formatException(record.exc_info)
        self._outbox.record(fields)


def _exit_on_signal(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # unwinds through child_main's finally: zero, stop, close


def _answer_alarms(alarm: socket.socket, link: CanLink) -> None:
    while True:
        try:
            request = alarm.recv(64)
        except OSError:
            return
        if not request:
            return  # the caller is gone; the call socket's end of file stops the robot
        stopped = link.emergency_halt(zero_frames=request[-1])
        log.warning("scout on %s: stopped at the controller's request (a signal)", link.channel)
        link.note("emergency halt", zeros_confirmed=stopped)
        with contextlib.suppress(OSError):
            alarm.send(b"z")


def _watch_parent(parent_pid: int, calls: socket.socket) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    # the parent is gone without the socket telling: end the calls, as its end of file would
    with contextlib.suppress(OSError):
        calls.shutdown(socket.SHUT_RDWR)


def _serve(conn: Connection, outbox: _Outbox, link: CanLink) -> None:
    while True:
        try:
            _, seq, method, args = conn.recv()
        except (EOFError, OSError):
            log.warning("scout on %s: the controller is gone; stopping the robot", link.channel)
            return
        except Exception as exc:  # noqa: BLE001 - a torn request: the controller was cut off mid-send
            log.error("scout on %s: unreadable request (%s); stopping the robot", link.channel, exc)
            return
        try:
            if method.startswith("_") or method == "emergency_halt":
                raise ScoutError(f"the sender process has no call {method!r}")
            attribute = getattr(link, method)
            value, ok = (attribute(*args) if callable(attribute) else attribute), True
        except Exception as exc:  # noqa: BLE001 - the caller raises it
            value, ok = _picklable(exc), False
        outbox.send(("reply", seq, ok, value))
        if method == "close":
            return


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any exception that does not survive the trip
        return ScoutError(f"{type(exc).__name__}: {exc}")
    return exc


def child_main(argv: list[str]) -> int:
    """The sender process: ``CALLS_FD ALARM_FD PARENT_PID``; see the module docstring."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for signum in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _exit_on_signal)
    sys.setswitchinterval(0.001)  # the sender thread waits at most 1 ms for this process's GIL
    calls_fd, alarm_fd, parent_pid = map(int, argv)
    calls = socket.socket(fileno=os.dup(calls_fd))  # to end the calls from _watch_parent
    conn = Connection(calls_fd)
    alarm = socket.socket(fileno=alarm_fd)
    init = conn.recv()
    sys.path[:] = init["sys_path"]  # so that the bus factory unpickles as it was pickled
    settings: LinkSettings = init["settings"]
    outbox = _Outbox(conn)
    root = logging.getLogger("scaleframe")
    root.setLevel(init["log_level"])
    root.addHandler(_ForwardingHandler(outbox))
    root.propagate = False
    try:
        link = CanLink(pickle.loads(conn.recv_bytes())(), settings)
    except Exception as exc:  # noqa: BLE001 - the caller raises it
        outbox.send(("failed", _picklable(exc)))
        return 1
    try:
        outbox.send(("ready",))
        threading.Thread(target=_answer_alarms, args=(alarm, link), name="scout-can-alarm",
                         daemon=True).start()
        threading.Thread(target=_watch_parent, args=(parent_pid, calls), name="scout-can-parent",
                         daemon=True).start()
        _serve(conn, outbox, link)
    finally:
        link.close()
        outbox.flush()
    return 0


if __name__ == "__main__":
    sys.exit(child_main(sys.argv[1:]))
