"""A Scout mini base for tests: the robot's side of CAN protocol version 2 on a python-can bus.

It answers 0x421 by switching its control mode (unless told not to), obeys 0x111 only in CAN
command mode and in the normal vehicle state, stops by itself 500 ms after the last 0x111, and
emits 0x211 every 100 ms and 0x221 and 0x311 every 20 ms (0x151 instead of 0x221 when it plays
protocol version 1 firmware); ``silence`` stops chosen frames. Its wheel counters integrate the
commanded motion with differential-drive kinematics; ``pose`` is its exact (arc-integrated)
pose, the ground truth the adapter's odometry is checked against. Every frame it hears is kept
with the ``time.monotonic()`` it heard it at (one clock for every process on the machine).

python-can's virtual buses connect only buses of one process, so a driver in process mode (its
bus and sender in a child process) needs the base in that child: :class:`BaseInSenderProcess`
gives the driver a bus factory that starts a ScoutBaseSim there, and gives the test the same
methods as a ScoutBaseSim (``frames``, ``motion_commands``, ``set_state``, ``silence``, ``pose``)
over a socket; the frames heard come back as they are heard, until the child exits.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import math
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import can
from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.can_driver import BusFactory

TICK = 0.02  # 0x221 / 0x311 period
STATUS_EVERY = 5  # 0x211 every 5 ticks = 100 ms
ROBOT_TIMEOUT = 0.5  # the base stops after this long without 0x111


@dataclass(frozen=True)
class Received:
    """A frame the base heard, with the time.monotonic() it heard it at."""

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
        self.silenced: set[int] = set()  # frame ids the base no longer emits
        self.ticks: list[tuple[float, float]] = []  # (when a 20 ms tick was due, when it ran)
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

    def silence(self, *can_ids: int) -> None:
        """Stop emitting these frames (all of them when none is named): a fault, a dead robot."""
        with self._lock:
            self.silenced |= set(can_ids) or {p.SYSTEM_STATE, p.MOTION_STATE, p.WHEEL_ODOMETRY,
                                              p.V1_MOTION_STATE}

    def frames(self, can_id: int) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.can_id == can_id]

    def motion_commands(self) -> list[tuple[float, float, float]]:
        """(timestamp, v, w) of every 0x111 heard."""
        return [(r.timestamp, *p.decode_motion_command(r.data))
                for r in self.frames(p.MOTION_COMMAND)]

    def stalls(self, since: float, until: float) -> tuple[float, float]:
        """How long the process holding the base could not run between ``since`` and ``until``, as
        its own 20 ms ticks show: (the longest stall, all stalls together), in seconds.

        A tick that runs late by more than the one before it was held up for the difference (the
        base then catches up, so lateness falls back); a loaded machine shows here, and a sender
        in the same process was held up as long. A timing test allows what this measured."""
        with self._lock:
            ticks = [(due, ran) for due, ran in self.ticks if since - 0.1 <= due <= until]
        lateness = [max(0.0, ran - due) for due, ran in ticks]
        held = [max(0.0, b - a) for a, b in zip([0.0, *lateness], lateness, strict=False)]
        return (max(lateness, default=0.0), sum(held))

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
            with self._lock:
                self.ticks.append((next_tick, now))
            self._integrate(now - last)
            last = now
            self._emit(count)
            count += 1
            next_tick += TICK

    def _hear(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        with self._lock:
            self.received.append(Received(time.monotonic(), msg.arbitration_id, data))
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
            silenced = set(self.silenced)
        frames = []
        if self.protocol == 1:
            frames.append((p.V1_MOTION_STATE, p.encode_motion_state(v, w)))
        else:
            frames.append((p.MOTION_STATE, p.encode_motion_state(v, w)))
            frames.append((p.WHEEL_ODOMETRY, p.encode_wheel_odometry(left, right)))
            if count % STATUS_EVERY == 0:
                frames.append((p.SYSTEM_STATE, p.encode_system_state(state, count // 5)))
        for can_id, data in frames:
            if can_id in silenced:
                continue
            self._bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


# -- the base inside the driver's sender process -----------------------------------------------


def open_bus_beside_a_base(address: str, channel: str, sim_kwargs: dict[str, Any]) -> can.BusABC:
    """A bus factory, called where the driver's bus lives (its sender process): start a
    ScoutBaseSim on ``channel`` there, report to the test listening at ``address``, and return
    the driver's bus on the same channel."""
    sim = ScoutBaseSim(channel, **sim_kwargs)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(address)
    _BaseServer(sim, Connection(sock.detach())).start()
    return can.Bus(channel=channel, interface="virtual")


class _BaseServer:
    """Beside the base: streams every frame it hears to the test and answers the test's calls."""

    def __init__(self, sim: ScoutBaseSim, conn: Connection) -> None:
        self.sim, self.conn = sim, conn
        self._send_lock = threading.Lock()
        self._flush_lock = threading.Lock()
        self._streamed = 0
        self._done = threading.Event()

    def start(self) -> None:
        threading.Thread(target=self._stream, name="base-stream", daemon=True).start()
        threading.Thread(target=self._answer, name="base-answer", daemon=True).start()
        atexit.register(self._finish)  # the last frames heard, before the process exits

    def _send(self, message: tuple[Any, ...]) -> None:
        with self._send_lock:
            self.conn.send(message)

    def _flush(self) -> None:
        with self._flush_lock:
            with self.sim._lock:
                new = self.sim.received[self._streamed:]
            if new:
                self._send(("rx", [(r.timestamp, r.can_id, r.data) for r in new]))
                self._streamed += len(new)

    def _stream(self) -> None:
        while not self._done.wait(0.005):
            try:
                self._flush()
            except OSError:
                return

    def _answer(self) -> None:
        while True:
            try:
                seq, name, args, kwargs = self.conn.recv()
            except (EOFError, OSError):
                return
            try:
                value = getattr(self.sim, args[0]) if name == "get" else getattr(self.sim, name)(*args, **kwargs)
                reply = ("reply", seq, True, value)
            except Exception as exc:  # noqa: BLE001 - raised again in the test
                reply = ("reply", seq, False, RuntimeError(f"the simulated base: {name}: {exc!r}"))
            with contextlib.suppress(OSError):
                self._send(reply)

    def _finish(self) -> None:
        self._done.set()
        with contextlib.suppress(OSError):
            self._flush()
            self._send(("bye",))
            self.conn.close()


class BaseInSenderProcess:
    """The test's side of a ScoutBaseSim that :meth:`bus_factory` starts beside the driver's bus.

    Pass ``bus_factory`` to ``ScoutCanDriver(..., bus_factory=...)``; the base starts with the
    driver (in its sender process, or in this process in thread mode) and stops when that
    process exits. ``received`` holds every frame it heard, as (monotonic time, id, data).
    """

    def __init__(self, **sim_kwargs: Any) -> None:
        self.channel = unique_channel("base")
        address = f"\0scout-base-{uuid.uuid4().hex}"  # Linux abstract socket: no file, loopback only
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(address)
        self._listener.listen(1)
        self._listener.settimeout(0.1)
        self.bus_factory = BusFactory(open_bus_beside_a_base, (address, self.channel, sim_kwargs))
        self.received: list[Received] = []
        self._cond = threading.Condition()
        self._replies: dict[int, Any] = {}
        self._conn: Connection | None = None
        self._gone = False
        self._closing = threading.Event()
        self._seq = itertools.count()
        self._send_lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="base-handle", daemon=True)
        self._thread.start()

    # -- a ScoutBaseSim's methods -----------------------------------------------------------

    def frames(self, can_id: int) -> list[Received]:
        with self._cond:
            return [r for r in self.received if r.can_id == can_id]

    def motion_commands(self) -> list[tuple[float, float, float]]:
        """(monotonic time, v, w) of every 0x111 heard."""
        return [(r.timestamp, *p.decode_motion_command(r.data)) for r in self.frames(p.MOTION_COMMAND)]

    def stalls(self, since: float, until: float) -> tuple[float, float]:
        """:meth:`ScoutBaseSim.stalls` of the base in the sender process."""
        return tuple(self._call("stalls", since, until))  # type: ignore[return-value]

    def set_state(self, *, vehicle_state: int | None = None, control_mode: int | None = None,
                  error_code: int | None = None) -> None:
        self._call("set_state", vehicle_state=vehicle_state, control_mode=control_mode, error_code=error_code)

    def silence(self, *can_ids: int) -> None:
        self._call("silence", *can_ids)

    @property
    def pose(self) -> tuple[float, float, float]:
        return self._call("get", "pose")

    @property
    def control_mode(self) -> int:
        return self._call("get", "control_mode")

    def wait_until_gone(self, timeout_s: float = 10.0) -> bool:
        """Wait until the process holding the base has exited (every frame it heard is in)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._gone, timeout_s)

    def close(self) -> None:
        self._closing.set()
        self._listener.close()
        with self._cond:
            conn = self._conn
        if conn is not None:
            conn.close()
        self._thread.join(timeout=1.0)

    def __enter__(self) -> BaseInSenderProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the socket -------------------------------------------------------------------------

    def _call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        with self._cond:
            if not self._cond.wait_for(lambda: self._conn is not None or self._gone, 10.0) or self._gone:
                raise RuntimeError("the simulated base is not running (no driver started it, or it exited)")
            conn = self._conn
        seq = next(self._seq)
        with self._send_lock:
            conn.send((seq, name, args, kwargs))
        with self._cond:
            if not self._cond.wait_for(lambda: seq in self._replies or self._gone, 5.0) or seq not in self._replies:
                raise RuntimeError(f"the simulated base did not answer {name}")
            ok, value = self._replies.pop(seq)
        if not ok:
            raise value
        return value

    def _run(self) -> None:
        while not self._closing.is_set():
            try:
                sock, _ = self._listener.accept()
                break
            except TimeoutError:
                continue
            except OSError:
                return
        else:
            return
        sock.setblocking(True)
        conn = Connection(sock.detach())
        with self._cond:
            self._conn = conn
            self._cond.notify_all()
        try:
            while True:
                message = conn.recv()
                with self._cond:
                    if message[0] == "rx":
                        self.received.extend(Received(*frame) for frame in message[1])
                    elif message[0] == "reply":
                        self._replies[message[1]] = message[2:]
                    else:  # "bye": the process is exiting
                        break
                    self._cond.notify_all()
        except (EOFError, OSError, TypeError):  # TypeError: close() took the handle mid-read
            pass
        finally:
            with self._cond:
                self._gone = True
                self._cond.notify_all()
