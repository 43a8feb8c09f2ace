"""The CAN driver against a simulated Scout mini base on python-can's virtual bus.

The driver runs in process mode, as on the robot: its bus and 50 Hz sender live in a sender
process, and the simulated base is started beside them there (``BaseInSenderProcess``).
"""

import json
import math
import time

import can
import pytest
from scaleframe_worlds.scout_real import protocol as p
from scaleframe_worlds.scout_real.can_driver import DriveRefused, ScoutCanDriver, ScoutError
from scout_base_sim import BaseInSenderProcess, ScoutBaseSim, unique_channel


@pytest.fixture
def base():
    with BaseInSenderProcess() as sim:
        yield sim


def make_driver(base, **kwargs):
    kwargs.setdefault("connect_timeout_s", 0.5)
    return ScoutCanDriver(base.channel, "virtual", bus_factory=base.bus_factory, **kwargs)


def drive(driver, linear, angular, seconds):
    """Command (linear, angular) every 100 ms for ``seconds``, like a 10 Hz caller."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        driver.command(linear, angular)
        time.sleep(0.1)


def test_enable_requests_can_command_mode_and_the_robot_enters_it(base):
    with make_driver(base) as driver:
        assert driver.mode == "process"
        driver.enable()
        assert base.control_mode == p.MODE_CAN
        assert base.frames(p.CONTROL_MODE_COMMAND)[0].data == bytes.fromhex("0100000000000000")
        status = driver.status()
        assert status.protocol == 2 and status.enabled and status.system.voltage == 26.1
        assert max(status.status_age_s, status.motion_age_s, status.odometry_age_s) < 0.2


def test_commands_go_on_the_wire_as_in_the_manual(base):
    with make_driver(base) as driver:
        driver.enable()
        driver.command(0.15, 0.0)
        time.sleep(0.06)
        driver.command(0.0, 0.05)
        time.sleep(0.06)
        sent = {r.data for r in base.frames(p.MOTION_COMMAND)}
        assert bytes.fromhex("0096000000000000") in sent
        assert bytes.fromhex("0000003200000000") in sent


def test_motion_commands_are_sent_at_50_hz(base):
    with make_driver(base) as driver:
        driver.enable()
        drive(driver, 0.2, 0.0, 1.2)
        stamps = [t for t, _, _ in base.motion_commands()]
        window = [t for t in stamps if stamps[0] + 0.1 <= t <= stamps[0] + 1.1]
        # a loaded machine may hold the sender's process up: its base's own ticks say how long
        _, held = base.stalls(window[0], window[-1])
    gaps = sorted(b - a for a, b in zip(window, window[1:], strict=False))
    median = gaps[len(gaps) // 2]  # the sender's period: a late frame moves two gaps, not the median
    assert 0.018 <= median <= 0.022, f"frames {1000 * median:.1f} ms apart"
    rate = (len(window) - 1) / (window[-1] - window[0] - held)  # frames per second the process could run
    assert 45.0 <= rate <= 55.0, f"sent at {rate:.1f} Hz (the process held up for {1000 * held:.0f} ms)"


@pytest.mark.parametrize("sender", ["process", "thread"])
def test_dead_man_sends_zero_200_ms_after_the_last_command(base, sender):
    with make_driver(base, sender=sender) as driver:
        assert driver.mode == sender
        driver.enable()
        t_command = time.monotonic()
        driver.command(0.5, 0.2)
        time.sleep(0.5)  # the caller hangs
        after = [(t, v, w) for t, v, w in base.motion_commands() if t >= t_command]
        # how long the process holding the sender (and its base) could not run about the dead-man
        held = base.stalls(t_command + 0.15, t_command + 0.35)[0]
    moving = [t for t, v, w in after if (v, w) == (0.5, 0.2)]
    first_zero = next(t for t, v, w in after if (v, w) == (0.0, 0.0) and t > moving[0])
    assert max(moving) < first_zero
    delay = first_zero - t_command
    # the dead-man fires at 200 ms, not on a 20 ms tick; the sender process has it on the wire by
    # 250 ms (thread mode only while this process gets its share of the CPU and the GIL), plus what
    # a loaded machine held that process up for
    limit = (0.25 if sender == "process" else 0.3) + held
    assert 0.2 <= delay <= limit, f"zero after {1000 * delay:.0f} ms (process held up {1000 * held:.0f} ms)"
    assert all((v, w) == (0.0, 0.0) for t, v, w in after if t >= first_zero)


def test_commands_are_clamped_to_the_robot_limits(base):
    with make_driver(base) as driver:
        driver.enable()
        assert driver.command(9.0, -9.0) == (3.0, -2.523)
        time.sleep(0.06)
        assert base.frames(p.MOTION_COMMAND)[-1].data == bytes.fromhex("0bb8 f625 0000 0000")


def test_commands_are_clamped_to_a_configured_lower_maximum(base):
    with make_driver(base, max_linear=0.5, max_angular=0.4) as driver:
        driver.enable()
        assert driver.command(-2.0, 2.0) == (-0.5, 0.4)
        time.sleep(0.06)
        assert p.decode_motion_command(base.frames(p.MOTION_COMMAND)[-1].data) == (-0.5, 0.4)


@pytest.mark.parametrize(
    ("base_kwargs", "error", "message"),
    [
        ({"vehicle_state": p.VEHICLE_ESTOP}, DriveRefused, "emergency stop"),
        ({"error_code": 0x0100}, DriveRefused, r"error bits 0x0100 \(motor driver\)"),
        ({"vehicle_state": p.VEHICLE_EXCEPTION}, DriveRefused, "exception"),
        ({"protocol": 1}, DriveRefused, "protocol version 1"),
        ({"control_mode": p.MODE_REMOTE}, ScoutError,
         "did not enter CAN command mode.*'remote control'.*control-mode switch"),
        ({"answers_mode_request": False}, ScoutError,
         "did not enter CAN command mode.*'standby'"),
    ],
    ids=["e-stop", "error-bits", "exception", "v1", "remote-mode", "no-answer-to-0x421"],
)
def test_enable_refuses_a_robot_that_must_not_drive(base_kwargs, error, message):
    with BaseInSenderProcess(**base_kwargs) as base, make_driver(base) as driver:
        with pytest.raises(error, match=message):
            driver.enable()
        with pytest.raises(ScoutError):
            driver.command(0.3, 0.0)
        assert not base.frames(p.MOTION_COMMAND)  # it never sent a single motion frame


def test_a_silent_bus_is_a_clear_error():
    with ScoutCanDriver(unique_channel("silent"), "virtual", sender="process", connect_timeout_s=0.2) as driver:
        with pytest.raises(ScoutError, match="no frames from the robot.*ip link set"):
            driver.enable()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"vehicle_state": p.VEHICLE_ESTOP}, "emergency stop"),
        ({"control_mode": p.MODE_REMOTE}, "remote control has taken over"),
        ({"error_code": 0x0004}, "remote signal lost"),
    ],
    ids=["e-stop", "remote-takes-over", "error-bits"],
)
def test_a_fault_while_driving_stops_the_robot_and_refuses_commands(base, change, message):
    with make_driver(base) as driver:
        driver.enable()
        driver.command(0.4, 0.0)
        time.sleep(0.05)
        base.set_state(**change)
        time.sleep(0.15)  # the next 0x211 (100 ms) carries the fault
        t_fault = time.monotonic()
        with pytest.raises(DriveRefused, match=message):
            driver.command(0.4, 0.0)
        time.sleep(0.05)
        later = [(v, w) for t, v, w in base.motion_commands() if t > t_fault]
        assert later and all(c == (0.0, 0.0) for c in later)
        assert driver.status().fault is not None


def test_can_silence_while_driving_is_a_fault(base):
    with make_driver(base, status_timeout_s=0.3) as driver:
        driver.enable()
        driver.command(0.4, 0.0)
        base.silence()  # the robot goes quiet
        time.sleep(0.4)
        with pytest.raises(DriveRefused, match="no system state"):
            driver.command(0.4, 0.0)


def angle_diff(a, b):
    return math.atan2(math.sin(a - b), math.cos(a - b))


def settled(driver, timeout_s: float = 10.0) -> None:
    """Wait until the driver has heard the base report standing still (0x221) and then an 0x311
    sent no earlier: its counters are the base's last. A fixed sleep is not enough on a loaded
    machine, where the last frames can come later than any sleep, and the pose read from the base
    would be ahead of the one its frames have told."""
    end = time.monotonic() + timeout_s
    still_since = None
    while time.monotonic() < end:
        status = driver.status()
        if still_since is None and status.motion is not None and (status.motion.linear, status.motion.angular) \
                == (0.0, 0.0):
            still_since = time.monotonic()
        if still_since is not None and status.odometry_age_s is not None and \
                time.monotonic() - status.odometry_age_s > still_since:
            return
        time.sleep(0.01)
    raise AssertionError("the base never reported standing still")


def test_odometry_follows_the_base_driving_straight_and_turning(base):
    with make_driver(base) as driver:
        driver.enable()
        drive(driver, 0.5, 0.0, 0.8)
        drive(driver, 0.3, 1.2, 1.0)
        driver.stop()
        settled(driver)
        truth, odom = base.pose, driver.pose
    assert truth[0] > 0.5 and truth[2] > 1.0  # it really drove and turned
    assert math.dist(truth[:2], odom[:2]) < 0.01
    assert abs(angle_diff(truth[2], odom[2])) < 0.01


def test_close_sends_zero_then_stops_sending_and_the_sender_process_exits(base):
    driver = make_driver(base)
    driver.enable()
    driver.command(0.5, 0.0)
    time.sleep(0.05)
    driver.close()
    t_closed = time.monotonic()
    assert base.wait_until_gone(timeout_s=2.0)  # the sender process (and the base in it) exited
    commands = base.motion_commands()
    assert commands[-1][1:] == (0.0, 0.0)
    assert not [t for t, _, _ in commands if t > t_closed]
    with pytest.raises(ScoutError, match="closed"):
        driver.command(0.5, 0.0)


def test_every_frame_is_logged_as_json_lines(base, tmp_path):
    log_path = tmp_path / "can.jsonl"
    with make_driver(base, log_path=log_path) as driver:
        driver.enable()
        driver.command(0.15, 0.0)
        time.sleep(0.15)
    records = [json.loads(line) for line in log_path.read_text().splitlines()]
    frames = {(r["dir"], r["id"]) for r in records if "dir" in r}
    assert {("tx", "0x421"), ("tx", "0x111"), ("rx", "0x211"), ("rx", "0x221"),
            ("rx", "0x311")} <= frames
    assert {"dir": "tx", "id": "0x111", "data": "0096000000000000", "linear": 0.15,
            "angular": 0.0}.items() <= next(r for r in records if r.get("data") ==
                                            "0096000000000000").items()
    assert any(r.get("event") == "halted" for r in records)


def test_an_opened_bus_is_driven_in_this_process_and_decodes_the_same(request):
    channel = unique_channel(request.node.name)
    with ScoutBaseSim(channel) as base, \
            ScoutCanDriver(channel, "virtual", bus=can.Bus(channel=channel, interface="virtual"),
                           connect_timeout_s=0.5) as driver:
        assert driver.mode == "thread"
        driver.enable()
        drive(driver, 0.5, 0.0, 0.5)
        driver.stop()
        settled(driver)
        assert math.dist(base.pose[:2], driver.pose[:2]) < 0.01
        assert driver.status().motion.linear == 0.0


def test_a_real_interface_gets_a_sender_process_and_a_bus_cannot_go_to_one():
    with pytest.raises(ScoutError, match="cannot open CAN channel 'nocan0' .*ip link set nocan0 up"):
        ScoutCanDriver("nocan0", "socketcan")  # opened in the sender process, which says why not
    with pytest.raises(ValueError, match="thread mode only"):
        ScoutCanDriver("x", "virtual", bus=object(), sender="process")


def test_the_thread_mode_is_refused_on_a_real_interface():
    with pytest.raises(ValueError, match="sender='thread' on the 'socketcan' interface.*sender process"):
        ScoutCanDriver("can0", "socketcan", sender="thread")


def test_a_version_1_status_frame_mid_drive_stops_the_robot_and_refuses_commands(request):
    channel = unique_channel(request.node.name)
    with ScoutBaseSim(channel) as base, ScoutCanDriver(channel, "virtual", connect_timeout_s=0.5) as driver, \
            can.Bus(channel=channel, interface="virtual") as intruder:
        driver.enable()
        driver.command(0.4, 0.0)
        time.sleep(0.05)
        intruder.send(can.Message(arbitration_id=p.V1_MOTION_STATE, data=p.encode_motion_state(0.4, 0.0),
                                  is_extended_id=False))
        time.sleep(0.05)  # well inside the 0.5 s after which a missing frame would be a fault
        t_fault = time.monotonic()
        with pytest.raises(DriveRefused, match=r"version 1 frame \(0x151.*among the robot's version 2 frames"):
            driver.command(0.4, 0.0)
        time.sleep(0.05)
        later = [(v, w) for t, v, w in base.motion_commands() if t > t_fault]
        assert later and all(c == (0.0, 0.0) for c in later)
        with pytest.raises(DriveRefused, match="0x151"):  # refused again until the world is reset
            driver.command(0.4, 0.0)
