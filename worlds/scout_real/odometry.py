"""Wheel odometry: the robot's cumulative left/right wheel distances (0x311) to a pose.

Differential-drive kinematics with an effective track width b. Between two 0x311 frames the
left and right wheels travel d_l and d_r; the base moves

    d = (d_r + d_l) / 2        (along its heading)
    dtheta = (d_r - d_l) / b   (counter-clockwise positive)

and the pose is advanced along the chord of that arc, exact for any constant (v, w) between the
two frames, however far apart they are:

    c = d * sin(dtheta / 2) / (dtheta / 2)      (the chord; c = d when dtheta = 0)
    x += c * cos(theta + dtheta / 2);  y += c * sin(theta + dtheta / 2);  theta += dtheta

Frames are 20 ms apart, but not always: a busy bus or a late reader brings one 0x311 after a gap,
and the counters it carries cover all of it. Taking the arc's length for its chord, as the
mid-heading rule does, is off by about d * dtheta^2 / 24 (18 mm after one second of turning at
1.2 rad/s and 0.3 m/s).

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
        half = 0.5 * dtheta
        chord = d * (math.sin(half) / half if abs(half) > 1e-6 else 1.0 - half * half / 6.0)
        heading = self.yaw + half
        self.x += chord * math.cos(heading)
        self.y += chord * math.sin(heading)
        self.yaw = math.atan2(math.sin(self.yaw + dtheta), math.cos(self.yaw + dtheta))

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)
