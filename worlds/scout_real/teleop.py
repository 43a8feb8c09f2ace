"""Keyboard teleoperation of the real Scout mini, recorded into a scaleframe dataset.

Three parts, each testable alone:

- :class:`TeleopState` turns key names into velocity commands and events (pure, no I/O);
- :class:`TrajectoryRecorder` turns (observation, action sent) rows into whole
  :class:`~scaleframe.data.writer.Trajectory` objects, with NaN ground truth: the chunks of one
  recording (a session is one recording, as a simulated collection's drive in one lighting is);
- a *key source* (:class:`TerminalKeys` on a real terminal, :class:`ScriptedKeys` in tests)
  delivers key names; :func:`teleop_session` joins them to a :class:`ScoutRealWorld` and a
  :class:`~scaleframe.data.writer.DatasetWriter`.

Keys: ``w``/``s`` (or up/down) raise/lower the forward speed by one step, ``a``/``d`` (or
left/right) step the turn rate left/right, space stops, ``r`` starts/stops recording a
trajectory, ``l`` toggles the lighting label of the next trajectory, ``c`` ends the trajectory in a
collision, ``q`` quits. Ending a trajectory (``r``, ``c``) also stops the robot: writing a long
trajectory takes longer than the driver's dead-man allows between commands, so the robot would
stop anyway, only later and less predictably.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TextIO

import numpy as np

from scaleframe.data.writer import DatasetWriter, Trajectory
from scaleframe.errors import ConfigError

if TYPE_CHECKING:
    from scaleframe_worlds.scout_real.can_driver import ScoutCanDriver
    from scaleframe_worlds.scout_real.config import ScoutRealConfig


class TeleoperatedWorld(Protocol):
    """What a session drives (:class:`scaleframe_worlds.scout_real.world.ScoutRealWorld`)."""

    config: ScoutRealConfig

    @property
    def driver(self) -> ScoutCanDriver:
        ...

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        ...

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        ...

#: the labels of a teleoperated trajectory's lighting (``collect.lighting``): the time of day, named
#: as the simulated data's two presets are, so negatives of the same condition pair alike
LIGHTING_LABELS: tuple[str, ...] = ("morning", "afternoon")

#: key name -> what it does; arrows arrive as escape sequences and are named here
KEY_ALIASES = {"up": "w", "down": "s", "left": "a", "right": "d"}
_ESCAPES = {b"\x1b[A": "up", b"\x1b[B": "down", b"\x1b[C": "right", b"\x1b[D": "left",
            b"\x1bOA": "up", b"\x1bOB": "down", b"\x1bOC": "right", b"\x1bOD": "left"}
HELP = ("keys: w/s speed up/down, a/d turn left/right, space stop, r record on/off, "
        "l lighting, c collision, q quit")
MIN_FRAMES = 2  # a shorter recording holds no transition and is discarded


class Event(StrEnum):
    """What a key asks for besides the velocity."""

    NONE = "none"
    START_RECORDING = "start recording"
    STOP_RECORDING = "stop recording"
    COLLISION = "collision"
    LIGHTING = "lighting"
    QUIT = "quit"


@dataclass(frozen=True)
class TeleopCommand:
    """The velocity to send from now on, and the event a key caused."""

    linear: float
    angular: float
    event: Event = Event.NONE


def default_lighting(now: datetime | None = None) -> str:
    """The lighting label for the time of day: ``morning`` before noon, else ``afternoon``."""
    now = now if now is not None else datetime.now()
    return LIGHTING_LABELS[0] if now.hour < 12 else LIGHTING_LABELS[1]


class TeleopState:
    """The keyboard's state machine: speed in whole steps, recording flag, lighting label.

    Speeds are held as step counts so that stepping up and down returns exactly to zero and
    clamping at the maxima is exact: ``linear = k_v * max_linear / linear_steps``.
    """

    def __init__(self, max_linear: float, max_angular: float, *, linear_steps: int = 10,
                 angular_steps: int = 5, lighting: str = LIGHTING_LABELS[0]) -> None:
        if lighting not in LIGHTING_LABELS:
            raise ConfigError(f"collect.lighting = {lighting!r}: expected one of "
                              f"{', '.join(LIGHTING_LABELS)}")
        self.max_linear, self.max_angular = max_linear, max_angular
        self.linear_steps, self.angular_steps = linear_steps, angular_steps
        self.lighting = lighting  # label of the next trajectory to start
        self.recording = False
        self.quit = False
        self._k_v = 0
        self._k_w = 0

    @property
    def linear(self) -> float:
        return self._k_v * self.max_linear / self.linear_steps

    @property
    def angular(self) -> float:
        return self._k_w * self.max_angular / self.angular_steps

    def command(self, event: Event = Event.NONE) -> TeleopCommand:
        return TeleopCommand(self.linear, self.angular, event)

    def stop(self) -> None:
        self._k_v = self._k_w = 0

    def handle(self, key: str) -> TeleopCommand:
        """Apply one key (a character or ``up``/``down``/``left``/``right``); unknown keys
        change nothing. After ``q`` every key returns zero velocity and ``QUIT``."""
        key = KEY_ALIASES.get(key, key.lower() if len(key) == 1 else key)
        if self.quit:
            return self.command(Event.QUIT)
        event = Event.NONE
        if key == "w":
            self._k_v = min(self._k_v + 1, self.linear_steps)
        elif key == "s":
            self._k_v = max(self._k_v - 1, -self.linear_steps)
        elif key == "a":  # positive w turns left (counter-clockwise), as in the action space
            self._k_w = min(self._k_w + 1, self.angular_steps)
        elif key == "d":
            self._k_w = max(self._k_w - 1, -self.angular_steps)
        elif key == " ":
            self.stop()
        elif key == "r":
            self.recording = not self.recording
            if self.recording:
                event = Event.START_RECORDING
            else:
                self.stop()
                event = Event.STOP_RECORDING
        elif key == "c":
            self.stop()  # a collision stops the robot, recording or not
            if self.recording:
                self.recording = False
                event = Event.COLLISION
        elif key == "l":
            self.lighting = LIGHTING_LABELS[1 - LIGHTING_LABELS.index(self.lighting)]
            event = Event.LIGHTING
        elif key in ("q", "\x03", "\x04"):  # q, and Ctrl-C / Ctrl-D should the terminal pass them
            self.stop()
            self.quit = True
            event = Event.QUIT
        return self.command(event)


class TrajectoryRecorder:
    """Collects one trajectory at a time and hands it over whole; the trajectories of one recorder
    are the chunks of one recording (one teleoperation session, one continuous drive).

    Row t is the observation at t, the action sent after it (as the driver clamped it), whether
    it ended in a collision, and the seconds since the trajectory's first observation. The robot
    has no ground truth: ``gt_pose`` is NaN and the trajectory says ``ground_truth = False``. Each
    trajectory's attributes say where it lies in the recording, as a simulated collection's do:
    ``recording``, ``recording_chunk`` (0-based, counting the trajectories handed over) and
    ``continues`` (its first row is the control step right after the previous one's last row,
    by the ``step`` numbers given to :meth:`add`).
    """

    def __init__(self, next_index: int = 0, recording: int = 0) -> None:
        self.next_index = next_index
        self.recording_id = recording
        self.chunk = 0  # the recording_chunk of the next trajectory handed over
        self._last_step: int | None = None  # the control step of the last row handed over
        self._first_step: int | None = None
        self._step: int | None = None
        self._rows: dict[str, list[Any]] | None = None
        self._lighting = ""
        self._t0 = 0.0
        self._start_unix = 0.0
        self._voltages: list[float] = []

    @property
    def recording(self) -> bool:
        return self._rows is not None

    @property
    def frames(self) -> int:
        return 0 if self._rows is None else len(self._rows["rgb"])

    @property
    def lighting(self) -> str:
        return self._lighting

    @property
    def seconds(self) -> float:
        return 0.0 if not self.frames else float(self._rows["time"][-1])  # type: ignore[index]

    def start(self, lighting: str) -> int:
        """Begin trajectory ``next_index`` with this lighting label; returns its index."""
        if self.recording:
            raise RuntimeError("a trajectory is already being recorded")
        self._rows = {k: [] for k in ("rgb", "odom", "action", "collision", "time")}
        self._lighting = lighting
        self._voltages = []
        return self.next_index

    def add(self, obs: Mapping[str, np.ndarray], action: Sequence[float], stamp: float,
            battery_voltage: float | None = None, step: int | None = None) -> None:
        """One row: ``obs`` seen at ``stamp`` (``time.monotonic()``), then ``action`` sent.
        ``step``: the session's control step of ``obs`` (without it no trajectory continues)."""
        if self._rows is None:
            raise RuntimeError("add() while not recording; call start() first")
        if not self._rows["rgb"]:
            self._t0, self._start_unix = stamp, time.time()
            self._first_step = step
        self._step = step
        self._rows["rgb"].append(np.asarray(obs["rgb"], np.uint8))
        self._rows["odom"].append(np.asarray(obs["odom"], np.float32))
        self._rows["action"].append(np.asarray(action, np.float32).reshape(2))
        self._rows["collision"].append(False)
        self._rows["time"].append(stamp - self._t0)
        if battery_voltage is not None:
            self._voltages.append(float(battery_voltage))

    def stop(self, ended_by: str = "stop", collision: bool = False) -> Trajectory | None:
        """End the trajectory; ``collision`` marks its last step. Returns it, or None (and
        keeps its index free) when it has fewer than :data:`MIN_FRAMES` frames."""
        rows, self._rows = self._rows, None
        if rows is None or len(rows["rgb"]) < MIN_FRAMES:
            return None
        if collision:
            rows["collision"][-1] = True
        n = len(rows["rgb"])
        continues = (self.chunk > 0 and self._first_step is not None and self._last_step is not None
                     and self._first_step == self._last_step + 1)
        attrs: dict[str, Any] = {"ground_truth": False, "teleoperated": True, "ended_by": ended_by,
                                 "start_unix_time": self._start_unix, "recording": self.recording_id,
                                 "recording_chunk": self.chunk, "continues": continues}
        if self._voltages:
            attrs["battery_voltage"] = [self._voltages[0], self._voltages[-1]]  # start, end
        traj = Trajectory(
            index=self.next_index, rgb=np.stack(rows["rgb"]), odom=np.stack(rows["odom"]),
            action=np.stack(rows["action"]), collision=np.array(rows["collision"], bool),
            time=np.array(rows["time"], np.float64),
            gt_pose=np.full((n, 3), np.nan, np.float32),  # no ground truth on the robot
            lighting=self._lighting, seed=-1,  # a real drive has no seed that replays it
            attrs=attrs)
        self.next_index += 1
        self.chunk += 1
        self._last_step = self._step
        return traj


# -- key sources ------------------------------------------------------------------------------


class KeySource(Protocol):
    """Delivers key names: single characters, or ``up``/``down``/``left``/``right``."""

    def read(self, timeout_s: float) -> list[str]:
        """Keys pressed since the last call, waiting at most ``timeout_s`` for the first."""
        ...


def parse_keys(data: bytes) -> list[str]:
    """Key names in a chunk of terminal input; unknown escape sequences are dropped."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        if data[i] == 0x1B:
            seq = data[i:i + 3]
            if seq in _ESCAPES:
                keys.append(_ESCAPES[seq])
                i += 3
                continue
            # another sequence (function keys...): skip ESC, its introducer and its parameters
            j = i + 1
            if j < len(data) and data[j] in b"[O":
                j += 1
                while j < len(data) and not 0x40 <= data[j] <= 0x7E:
                    j += 1
                j += 1
            i = j
            continue
        keys.append(chr(data[i]))
        i += 1
    return keys


class TerminalKeys(AbstractContextManager["TerminalKeys"]):
    """Keys from an interactive terminal, read without Enter and without echo.

    Inside ``with``, the terminal is in cbreak mode (raw input, but Ctrl-C still interrupts, so
    the operator can always stop the program); leaving the block restores it, also on errors and
    Ctrl-C. Not a terminal (a pipe, a file, a service) is a one-line ConfigError.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        stream = stream if stream is not None else sys.stdin
        try:
            fd = stream.fileno()
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is both
            fd = -1
        if fd < 0 or not os.isatty(fd):
            raise ConfigError("--teleop needs an interactive terminal, and stdin is not one; run "
                              "`scaleframe collect --teleop` in a terminal, not from a pipe or script")
        self._fd = fd
        self._saved: Any = None

    def __enter__(self) -> TerminalKeys:
        import termios
        import tty

        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd, termios.TCSANOW)
        return self

    def __exit__(self, *exc: object) -> None:
        import termios

        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def read(self, timeout_s: float) -> list[str]:
        import select

        ready, _, _ = select.select([self._fd], [], [], timeout_s)
        if not ready:
            return []
        data = os.read(self._fd, 64)
        # an arrow's escape sequence can be split across reads: wait a moment for its tail
        while data[-1:] == b"\x1b" or data[-2:] in (b"\x1b[", b"\x1bO"):
            if not select.select([self._fd], [], [], 0.02)[0]:
                break
            data += os.read(self._fd, 64)
        return parse_keys(data)


class ScriptedKeys:
    """A key source that plays a script: each ``read`` returns the next batch of keys (one batch
    per control step). After the script it answers ``q``, so a session always ends."""

    def __init__(self, batches: Iterable[Sequence[str]]) -> None:
        self._batches: Iterator[Sequence[str]] = iter(batches)

    def read(self, timeout_s: float) -> list[str]:
        return list(next(self._batches, ["q"]))


# -- the status line ---------------------------------------------------------------------------


class StatusLine:
    """One line redrawn in place; messages are printed above it."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self._shown = False

    def show(self, text: str) -> None:
        self.stream.write("\r" + text + "\x1b[K")  # carriage return, text, clear the rest
        self.stream.flush()
        self._shown = True

    def say(self, message: str) -> None:
        self.stream.write(("\r\x1b[K" if self._shown else "") + message + "\n")
        self.stream.flush()
        self._shown = False

    def end(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


def status_text(state: TeleopState, recorder: TrajectoryRecorder, written: int,
                battery_voltage: float | None) -> str:
    """The status line: speed command, recording, frames, lighting, battery."""
    if recorder.recording:
        rec = (f"REC #{recorder.next_index} {recorder.lighting}: {recorder.frames} frames "
               f"{recorder.seconds:.1f} s")
    else:
        rec = "not recording (r)"
    battery = f"{battery_voltage:.1f} V" if battery_voltage is not None else "? V"
    return (f"v {state.linear:+.2f} m/s  w {state.angular:+.2f} rad/s | {rec} | next: "
            f"{state.lighting} | battery {battery} | written {written}")


# -- the session -------------------------------------------------------------------------------


def teleop_session(
    world: TeleoperatedWorld,
    out: str | Path,
    attrs: Mapping[str, Any],
    *,
    lighting: str | None = None,
    keys: KeySource | None = None,
    stream: TextIO | None = None,
) -> dict[str, int]:
    """Drive ``world`` from the keyboard at its control rate and record into ``out``.

    The session is one recording (a recording number the dataset does not hold yet) and its
    trajectories are that recording's chunks, in order: the world is reset once, at the start, so
    the wheel odometry runs on from one trajectory to the next.

    attrs:    the dataset's root attributes (see :class:`DatasetWriter`); a resumed file must
              have the same ones, and new trajectory indices continue after those in it.
    lighting: label of the first trajectory (default: by the time of day).
    keys:     where keys come from (default: this process's terminal).

    Returns ``{"written", "frames", "already_there", "discarded"}``. The robot is stopped when
    the session ends, whichever way it ends; an open trajectory is written first if it has at
    least :data:`MIN_FRAMES` frames (quit, Ctrl-C, or a robot or camera fault).
    """
    # the terminal check comes first, so a script fails before the file or the robot is touched
    source: AbstractContextManager[KeySource] = TerminalKeys() if keys is None else nullcontext(keys)
    config = world.config
    state = TeleopState(config.max_linear, config.max_angular,
                        linear_steps=config.teleop_linear_steps,
                        angular_steps=config.teleop_angular_steps,
                        lighting=lighting if lighting is not None else default_lighting())
    status = StatusLine(stream)
    counts = {"written": 0, "frames": 0, "already_there": 0, "discarded": 0}
    with source as key_source, DatasetWriter(out, dict(attrs)) as writer:
        stored = writer.trajectory_attrs()
        counts["already_there"] = len(stored)
        recording = max((int(a["recording"]) for a in stored.values() if "recording" in a), default=-1) + 1
        recorder = TrajectoryRecorder(max(stored, default=-1) + 1, recording)

        def finish(ended_by: str, collision: bool = False) -> None:
            index, frames = recorder.next_index, recorder.frames
            traj = recorder.stop(ended_by, collision)
            if traj is None:
                counts["discarded"] += 1
                status.say(f"trajectory {index}: {frames} frame(s), too short, discarded")
                return
            writer.write(traj)
            counts["written"] += 1
            counts["frames"] += traj.length
            what = ", ends in a collision" if collision else ""
            status.say(f"trajectory {index} written: {traj.length} frames, {traj.lighting}{what}")

        status.say(HELP)
        try:
            obs, info = world.reset()  # the only reset: odometry runs on through the session
            stamp, step = time.monotonic(), 0
            while not state.quit:
                for key in key_source.read(0.0):
                    command = state.handle(key)
                    if command.event is Event.START_RECORDING:
                        recorder.start(state.lighting)
                    elif command.event is Event.STOP_RECORDING:
                        world.driver.stop()  # zero now, not after the write (see the module doc)
                        finish("stop")
                    elif command.event is Event.COLLISION:
                        world.driver.stop()
                        finish("collision", collision=True)
                    elif command.event is Event.QUIT:
                        break
                if state.quit:
                    break
                action = np.array([state.linear, state.angular], np.float32)
                next_obs, _, _, _, info = world.step(action)
                if recorder.recording:
                    recorder.add(obs, info["command"], stamp, info.get("battery_voltage"), step)
                obs, stamp, step = next_obs, time.monotonic(), step + 1
                status.show(status_text(state, recorder, counts["written"],
                                        info.get("battery_voltage")))
        finally:
            try:
                world.driver.halt()  # zero velocity, then silence: stopped before anything else
            finally:
                if recorder.recording:
                    finish("quit" if state.quit else "interrupted")
                status.end()
    return counts
