"""The robot stops when its controller does: hangs, a held GIL, signals, frames that stop coming.

Every time is measured at the robot: the simulated base runs beside the driver's bus in the
sender process and stamps each 0x111 with the time.monotonic() it heard it at (one clock for
every process on the machine). The zero must be on the wire within 250 ms of the last command;
the dead-man fires at 200 ms, so 50 ms are left for the sender's own work. A busy machine may
hold the whole sender process up for longer than that: the base runs in the same process and
records how late its own 20 ms ticks ran (``stalls``), and a bound allows exactly that long, so
the tests hold on a loaded machine and a quiet one checks the 250 ms itself.
"""

import ctypes
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.can_driver import DriveRefused, ScoutCanDriver, ScoutError
from scout_base_sim import BaseInSenderProcess

LIMIT_S = 0.25  # the zero is on the wire within this long of the last command
HANGS = 40
TESTS = Path(__file__).parent


@pytest.fixture
def base():
    with BaseInSenderProcess() as sim:
        yield sim


def make_driver(base, **kwargs):
    kwargs.setdefault("connect_timeout_s", 2.0)  # a loaded machine may start the base late
    return ScoutCanDriver(base.channel, "virtual", bus_factory=base.bus_factory, **kwargs)


def zero_latency(base, since, until=None):
    """Seconds from ``since`` to the first zero the base heard after motion, or None."""
    frames = [(t, v, w) for t, v, w in base.motion_commands() if t >= since and (until is None or t < until)]
    moving = [t for t, v, w in frames if (v, w) != (0.0, 0.0)]
    zeros = [t for t, v, w in frames if (v, w) == (0.0, 0.0) and moving and t > moving[0]]
    return zeros[0] - since if zeros else None


class BusyThread:
    """Another Python thread in the controller's process that never sleeps."""

    def __init__(self):
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def _spin(self):
        while not self._done.is_set():
            sum(i * i for i in range(1000))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


@pytest.mark.slow
def test_the_zero_lands_within_250_ms_of_the_last_command_in_every_hang(base):
    # (thread mode shares its GIL with the busy thread: on a loaded machine its zero can come
    # past 250 ms, which is why a robot gets the sender process)
    with make_driver(base) as driver, BusyThread():
        assert driver.mode == "process"
        driver.enable()
        starts = []
        for _ in range(HANGS):
            starts.append(time.monotonic())
            driver.command(0.5, 0.2)
            time.sleep(0.3)  # the controller hangs
        time.sleep(0.05)
        starts.append(time.monotonic())
        latencies = [zero_latency(base, t, until) for t, until in zip(starts, starts[1:], strict=False)]
        # how long the sender's process could not run about each dead-man (its base's ticks show it)
        held = [base.stalls(t + 0.15, t + 0.3)[0] for t in starts[:-1]]
    assert None not in latencies, f"no zero after motion in hangs {[i for i, x in enumerate(latencies) if x is None]}"
    print(f"zero after {1000 * min(latencies):.1f}-{1000 * max(latencies):.1f} ms over {HANGS} hangs "
          f"(the process held up for at most {1000 * max(held):.1f} ms)")
    late = [(round(1000 * x, 1), round(1000 * h, 1)) for x, h in zip(latencies, held, strict=True)
            if not 0.2 <= x <= LIMIT_S + h]
    assert not late, f"(zero after ms, process held up ms): {late}"


def test_a_controller_that_holds_its_gil_does_not_stop_the_50_hz_stream(base):
    ticks = []

    def tick():  # a thread of the controller: it cannot run while the GIL is held
        while len(ticks) < 5000:
            ticks.append(time.monotonic())
            time.sleep(0.001)

    with make_driver(base) as driver:
        # the sender and the base live in another process: the caller's GIL cannot hold them up, so
        # what `stalls` allows below is the machine's load, never the held GIL
        assert driver.mode == "process" and driver.sender_pid != os.getpid()
        driver.enable()
        for _ in range(5):
            driver.command(0.5, 0.0)
            time.sleep(0.04)
        threading.Thread(target=tick, daemon=True).start()
        t_last = time.monotonic()
        driver.command(0.5, 0.0)
        ctypes.PyDLL(None).usleep(1_500_000)  # a C call that keeps the GIL for 1.5 s
        t_end = time.monotonic()
        time.sleep(0.05)
        frames = [(t, v, w) for t, v, w in base.motion_commands() if t_last <= t <= t_end]
        longest, total = base.stalls(t_last, t_end)
        held_at_zero = base.stalls(t_last + 0.15, t_last + 0.3)[0]
    assert not [t for t in ticks if t_last + 0.05 < t < t_end - 0.05], "the GIL was not held"
    stamps = [t for t, _, _ in frames]
    # 50 Hz for the whole hang (75 frames), less what the machine held the sender's process up for
    assert stamps[-1] > t_end - 0.05 - longest and len(frames) >= 60 - 50 * total, (len(frames), total)
    assert max(b - a for a, b in zip(stamps, stamps[1:], strict=False)) < 0.05 + longest
    latency = zero_latency(base, t_last, t_end)
    print(f"held GIL: zero after {1000 * latency:.1f} ms (the sender's process held up for at most "
          f"{1000 * held_at_zero:.1f} ms)")
    assert 0.2 <= latency <= LIMIT_S + held_at_zero
    assert all((v, w) == (0.0, 0.0) for t, v, w in frames if t >= t_last + latency)


CONTROLLER = """
import pickle, signal, sys, time
signal.signal(signal.SIGHUP, signal.SIG_DFL)  # as in a terminal, even when the tests run under nohup
from scaleframe_worlds.scout_real.can_driver import ScoutCanDriver
factory = pickle.loads(bytes.fromhex(sys.argv[1]))
with ScoutCanDriver("base", "virtual", bus_factory=factory, connect_timeout_s=2.0) as driver:
    driver.enable()
    print("driving", flush=True)
    while True:
        driver.command(0.5, 0.3)
        time.sleep(0.05)
"""


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGTERM, 128 + signal.SIGTERM),
                                                 (signal.SIGHUP, 128 + signal.SIGHUP),
                                                 (signal.SIGKILL, -signal.SIGKILL)],
                         ids=["SIGTERM", "SIGHUP", "SIGKILL"])
def test_a_controller_ended_by_a_signal_leaves_zero_as_the_last_frames(base, signum, status):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    controller = subprocess.Popen([sys.executable, "-c", CONTROLLER, pickle.dumps(base.bus_factory).hex()],
                                  stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert controller.stdout.readline().strip() == "driving"
        time.sleep(0.3)
        t_signal = time.monotonic()
        controller.send_signal(signum)
        assert controller.wait(timeout=10) == status  # 143 / 129: the conventional status
    finally:
        controller.kill()
    assert base.wait_until_gone()  # the sender process exited too: the base lived there
    commands = base.motion_commands()
    before = [(v, w) for t, v, w in commands if t < t_signal]
    assert before[-1] == (0.5, 0.3)  # it was driving when the signal came
    assert [c[1:] for c in commands[-3:]] == [(0.0, 0.0)] * 3
    first_zero = next(t for t, v, w in commands if t >= t_signal and (v, w) == (0.0, 0.0))
    assert first_zero - t_signal < LIMIT_S
    assert all((v, w) == (0.0, 0.0) for t, v, w in commands if t >= first_zero)


@pytest.mark.parametrize(("can_id", "message"),
                         [(p.WHEEL_ODOMETRY, r"^odometry \(0x311\) has not come for 0\.\d s on .*ip -details"),
                          (p.MOTION_STATE, r"^motion state \(0x221\) has not come for 0\.\d s on .*firmware")],
                         ids=["0x311", "0x221"])
def test_a_frame_that_stops_coming_stops_the_robot_and_is_named(base, can_id, message):
    with make_driver(base) as driver:
        driver.enable()
        driver.command(0.4, 0.0)
        time.sleep(0.1)
        base.silence(can_id)  # 0x211 still comes: the bus is up
        t_silence = time.monotonic()
        with pytest.raises(DriveRefused, match=message):
            while time.monotonic() < t_silence + 2.0:
                driver.command(0.4, 0.0)
                time.sleep(0.05)
        refused_after = time.monotonic() - t_silence
        status = driver.status()
        time.sleep(0.05)
    assert 0.45 <= refused_after <= 0.8  # status_timeout_s = 0.5 s after the last frame came
    age = status.odometry_age_s if can_id == p.WHEEL_ODOMETRY else status.motion_age_s
    assert age > 0.5 and status.status_age_s < 0.2 and not status.enabled
    assert "has not come" in status.fault
    later = [(v, w) for t, v, w in base.motion_commands() if t > t_silence + refused_after + 0.05]
    assert later and all(c == (0.0, 0.0) for c in later)


def test_sigterm_handlers_chain_to_the_previous_one_and_come_back_on_close(base):
    heard = []

    def previous(signum, frame):
        heard.append(signum)

    before = signal.signal(signal.SIGTERM, previous)
    try:
        with make_driver(base) as driver:
            assert signal.getsignal(signal.SIGTERM) is not previous  # the driver's handler is in front
            driver.enable()
            driver.command(0.5, 0.0)
            time.sleep(0.1)
            t_signal = time.monotonic()
            os.kill(os.getpid(), signal.SIGTERM)  # the previous handler returns: no exit
            time.sleep(0.1)
            assert heard == [signal.SIGTERM] and not driver.enabled  # stopped first, then chained
            commands = base.motion_commands()
        assert signal.getsignal(signal.SIGTERM) is previous  # the last close restored it
    finally:
        signal.signal(signal.SIGTERM, before)
    first_zero = next(t for t, v, w in commands if t >= t_signal and (v, w) == (0.0, 0.0))
    assert first_zero - t_signal < 0.05 and all((v, w) == (0.0, 0.0) for t, v, w in commands if t >= first_zero)


def test_a_sender_process_ended_by_sigterm_zeroes_the_robot_and_the_driver_says_so(base):
    with make_driver(base) as driver:
        driver.enable()
        driver.command(0.5, 0.0)
        time.sleep(0.1)
        t_signal = time.monotonic()
        os.kill(driver.sender_pid, signal.SIGTERM)
        assert base.wait_until_gone()
        with pytest.raises(ScoutError, match=r"the CAN sender process \(pid \d+\) has exited \(status 143\)"):
            driver.command(0.5, 0.0)
    after = [(t, v, w) for t, v, w in base.motion_commands() if t >= t_signal]
    first_zero = next(t for t, v, w in after if (v, w) == (0.0, 0.0))
    assert first_zero - t_signal < 0.05 and all((v, w) == (0.0, 0.0) for t, v, w in after if t >= first_zero)
