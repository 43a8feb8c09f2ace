"""Wheel odometry: the robot's cumulative left/right wheel distances (0x311) to a pose.

Differential-drive kinematics with an effective track width b. Between two 0x311 frames the
left and right wheels travel d_l and d_r; the base moves

    d = (d_r + d_l) / 2        (along its heading)
    dtheta = (d_r - d_l) / b   (counter-clockwise positive)

and the pose is advanced along the mid-heading of the step (second-order, exact for arcs of
small dtheta at 50 Hz):

    x += d * cos(theta + dtheta / 2);  y += d * sin(theta + dtheta / 2);  theta += dtheta

A skid-steer base slips its wheels sideways when it turns, so its effective track is larger than
the wheel spacing: calibrate ``track_width`` by turning in place (measured yaw vs. wheel travel).
Like all wheel odometry this drifts; nothing in scaleframe treats it as ground truth.
"""

from __future__ import annotations

import math

_WRAP = 2**32


def _counter_delta(new: int, old: int) -> int:
    # The robot's counters are int32 and wrap; the shortest signed difference is the motion.
    return (new - old + 2**31) % _WRAP - 2**31


class DifferentialDriveOdometry:
    """Integrates wheel-distance counters into ``(x, y, yaw)`` from the first reading on."""

    def __init__(self, track_width: float) -> None:
        if track_width <= 0:
            raise ValueError(f"track_width must be positive, got {track_width}")
        self.track_width = track_width
        self._last: tuple[int, int] | None = None
        self.x = self.y = self.yaw = 0.0

    def reset(self) -> None:
        """Put the pose at the origin; the next reading is the new reference."""
        self._last = None
        self.x = self.y = self.yaw = 0.0

    def update(self, left_mm: int, right_mm: int) -> None:
        """Advance by the wheel travel since the previous reading (the first only sets it)."""
        if self._last is None:
            self._last = (left_mm, right_mm)
            return
        d_l = _counter_delta(left_mm, self._last[0]) / 1000.0
        d_r = _counter_delta(right_mm, self._last[1]) / 1000.0
        self._last = (left_mm, right_mm)
        d = 0.5 * (d_r + d_l)
        dtheta = (d_r - d_l) / self.track_width
        heading = self.yaw + 0.5 * dtheta
        self.x += d * math.cos(heading)
        self.y += d * math.sin(heading)
        self.yaw = math.atan2(math.sin(self.yaw + dtheta), math.cos(self.yaw + dtheta))

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)
