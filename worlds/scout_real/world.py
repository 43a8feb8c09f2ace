"""The real Scout mini as a scaleframe ``World``: the same observation and action as simulation.

Observation ``{"rgb": uint8 [S, S, 3], "odom": float32 [3]}`` (wheel-odometry x, y, yaw since the
last reset), action ``float32 [2]`` = (v m/s, w rad/s), clipped to ``action_space`` (the
configured maxima). ``info`` has ``collision`` False (the robot has no collision sensor) and
``pose`` None (there is no ground truth), plus the command actually sent and the battery voltage.

Timing: ``step`` hands the command to the CAN driver (which repeats it at 50 Hz), waits for the
next tick of a fixed clock at ``control_rate_hz``, then reads a frame and the odometry. While it
waits it renews the command every ``command_timeout_s / 2``, so the driver's dead-man (200 ms)
measures only the caller's own time between two steps: a caller that takes longer than
``command_timeout_s`` from the end of one ``step`` to the next gets zero velocity until it
commands again.

Safety: any exception inside ``reset`` or ``step`` (Ctrl-C, a camera that stops, a robot fault)
first stops the robot — zero velocity, then no more motion frames — and then propagates; errors
a user can act on come back with "the robot was stopped" appended. ``close`` does the same.

Data: ``teleop`` drives the robot from the keyboard and records a dataset (``collect --teleop``,
see ``teleop.py``); ``dataset_attrs`` are that dataset's root attributes.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scaleframe_worlds.scout_real.camera import Camera
from scaleframe_worlds.scout_real.can_driver import ScoutCanDriver
from scaleframe_worlds.scout_real.config import ScoutRealConfig

from scaleframe.errors import ScaleframeError

if TYPE_CHECKING:
    from scaleframe_worlds.scout_real.teleop import KeySource

log = logging.getLogger("scaleframe.scout_real.world")

T = TypeVar("T")


class ScoutRealWorld(gym.Env):
    """The real robot behind the World protocol; ``driver``/``camera`` may be injected."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        config: ScoutRealConfig | None = None,
        *,
        driver: ScoutCanDriver | None = None,
        camera: Camera | None = None,
    ) -> None:
        self.config = config = config if config is not None else ScoutRealConfig()
        self.control_rate_hz = config.control_rate_hz
        self.period = 1.0 / config.control_rate_hz
        size = config.image_size
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "odom": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        })
        self.action_space = spaces.Box(
            low=np.array([-config.max_linear, -config.max_angular], np.float32),
            high=np.array([config.max_linear, config.max_angular], np.float32),
            dtype=np.float32,
        )
        self._driver = driver if driver is not None else ScoutCanDriver(
            config.can_channel, config.can_interface,
            max_linear=config.max_linear, max_angular=config.max_angular,
            track_width=config.track_width, send_rate_hz=config.command_rate_hz,
            command_timeout_s=config.command_timeout_s, status_timeout_s=config.status_timeout_s,
            connect_timeout_s=config.connect_timeout_s,
            tolerated_error_bits=config.tolerated_error_bits, log_path=config.log_path,
        )
        try:
            self._camera = camera if camera is not None else Camera(
                config.camera, size, resize=config.resize, timeout_s=config.camera_timeout_s,
                max_failures=config.camera_max_failures)
        except BaseException:
            self._driver.close()
            raise
        self._next_tick: float | None = None
        self._closed = False

    @property
    def driver(self) -> ScoutCanDriver:
        return self._driver

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Enter CAN command mode, zero the odometry, return the first observation.

        The robot does not move: a real episode starts wherever the robot stands.
        """
        super().reset(seed=seed)
        return self._guarded(self._reset)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Command (v, w), wait for the next control tick, observe. Reward -1 per step; the
        robot cannot tell when a goal is reached, so it never terminates by itself."""
        return self._guarded(lambda: self._step(action))

    def close(self) -> None:
        """Zero velocity, stop sending, release the bus and the camera. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._driver.close()
        finally:
            self._camera.close()

    # -- data collection by keyboard (``scaleframe collect --teleop``) ----------------------

    def dataset_attrs(self) -> dict[str, Any]:
        """Root attributes of a dataset recorded on the robot; it has no ground truth."""
        config, n = self.config, self.config.image_size
        return {"scenario": "scout-real", "world_seed": 0, "rate_hz": self.control_rate_hz,
                "image_size": [n, n], "camera_fov_deg": config.camera_fov_deg,
                "v_max": config.max_linear, "w_max": config.max_angular,
                "ground_truth": False, "teleoperated": True}

    def teleop(self, out: str | Path, attrs: Mapping[str, Any], *, lighting: str | None = None,
               keys: KeySource | None = None, stream: TextIO | None = None) -> dict[str, int]:
        """Drive from the keyboard and record trajectories into ``out`` (see ``teleop.py``);
        ``attrs`` are the file's root attributes, e.g. :meth:`dataset_attrs` plus the config."""
        from scaleframe_worlds.scout_real.teleop import teleop_session

        return teleop_session(self, out, attrs, lighting=lighting, keys=keys, stream=stream)

    # -- inside the guard ------------------------------------------------------------------

    def _reset(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if self._closed:
            raise ScaleframeError("the scout-real world is closed; build a new one")
        self._driver.enable()  # sends zero velocity until the first step
        rgb = self._camera.read()
        self._next_tick = time.monotonic() + self.period
        return self._observation(rgb), self._info((0.0, 0.0))

    def _step(self, action: np.ndarray
              ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._next_tick is None:
            raise ScaleframeError("step() before reset(): reset the scout-real world first")
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must be float32 [2] (v m/s, w rad/s), got shape "
                             f"{np.shape(action)}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        linear, angular = float(a[0]), float(a[1])
        sent = self._driver.command(linear, angular)
        # the command is renewed while step itself waits: the dead-man is for a caller that hangs
        renew_s = 0.5 * self._driver.command_timeout_s
        while (delay := self._next_tick - time.monotonic()) > 0:
            time.sleep(min(delay, renew_s))
            self._driver.command(linear, angular)
        # a fixed clock, re-anchored after an overrun so a slow step is not followed by a burst
        self._next_tick = max(self._next_tick + self.period, time.monotonic())
        rgb = self._camera.read()
        return self._observation(rgb), -1.0, False, False, self._info(sent)

    def _observation(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        return {"rgb": rgb, "odom": np.asarray(self._driver.pose, dtype=np.float32)}

    def _info(self, sent: tuple[float, float]) -> dict[str, Any]:
        status = self._driver.status()
        return {
            "pose": None,  # no ground truth on the robot
            "collision": False,  # unknown: the robot has no collision sensor
            "command": sent,  # (v, w) as clamped and sent
            "battery_voltage": status.system.voltage if status.system is not None else None,
        }

    def _guarded(self, body: Callable[[], T]) -> T:
        try:
            return body()
        except BaseException as exc:
            self._stop_robot(exc)
            if isinstance(exc, ScaleframeError):
                raise type(exc)(f"{exc}; the robot was stopped") from None
            raise

    def _stop_robot(self, exc: BaseException) -> None:
        if isinstance(exc, KeyboardInterrupt):
            what = "interrupted (Ctrl-C)"
        elif isinstance(exc, SystemExit):
            what = f"exiting (status {exc.code})"  # e.g. SIGTERM, through the driver's handler
        else:
            what = str(exc)
        try:
            self._driver.halt()
        except Exception as halt_exc:  # noqa: BLE001 - the original error must still propagate
            log.error("scout-real: stopping the robot failed too: %s", halt_exc)
        log.error("scout-real: %s; the robot was stopped", what)
