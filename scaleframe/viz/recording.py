"""A trial as the page plays it: static and reset commands, then one frame per control step.

A frame holds the packed meshcat commands of that step (base64, ready for JSON) and the
heads-up display: the camera frame, mode, localized node, value, action and plan cost. The
same recording feeds the live server, a replay and the self-contained page.
"""

from __future__ import annotations

import base64
import math
import threading
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from scaleframe.viz.scene import StepView


def b64(cmds: list[bytes]) -> list[str]:
    return [base64.b64encode(c).decode("ascii") for c in cmds]


def image_data_url(rgb: np.ndarray | None, quality: int = 90) -> str | None:
    """A small RGB frame as an inline JPEG (a few kB at 64 x 64), or None."""
    if rgb is None:
        return None
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii") if ok else None


def _num(value: Any) -> float | None:
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def hud(view: StepView) -> dict[str, Any]:
    """What the page prints beside the scene for one step (JSON-able)."""
    out: dict[str, Any] = {
        "t": view.t, "time_s": round(view.time_s, 2), "mode": view.mode, "variant": view.variant,
        "node": view.node, "value": _num(view.value), "action": [round(float(a), 3) for a in view.action],
        "geodesic": _num(view.geodesic), "route_len": len(view.route),
        "pose": None if view.pose is None else [round(float(p), 3) for p in view.pose],
        "image": image_data_url(view.rgb),
    }
    if view.plan is not None:
        p = view.plan
        out["plan"] = {"cost": _num(p.cost), "terms": {k: _num(v) for k, v in p.terms.items()},
                       "subgoal_nodes": p.subgoal_nodes, "novel": sum(n is None for n in p.subgoal_nodes),
                       "candidates": p.candidates}
    return out


@dataclass
class Recording:
    """Everything a page needs to show one trial; frames may keep arriving while it is live."""

    info: dict[str, Any]
    static: list[str]
    reset: list[str]
    frames: list[dict[str, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, view: StepView, cmds: list[bytes], images: dict[int, str] | None = None) -> dict[str, Any]:
        frame = {"t": view.t, "cmds": b64(cmds), "hud": hud(view), "images": images or {}}
        with self.lock:
            self.frames.append(frame)
        return frame

    def snapshot(self, start: int = 0) -> dict[str, Any]:
        with self.lock:
            return {"info": dict(self.info), "static": self.static, "reset": self.reset,
                    "frames": self.frames[start:]}
