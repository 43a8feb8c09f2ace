"""The robot's forward camera: frames delivered exactly as the simulated world delivers them.

Sources: a V4L2 device path (``/dev/video4``), a device index (``4``), a video file (replay and
tests) through OpenCV's ``VideoCapture``, or ``"realsense"`` through ``pyrealsense2`` where it is
installed (x86_64 wheels only).

Every frame becomes ``uint8 [S, S, 3]`` RGB (S = ``image_size``) by :func:`to_model_frame`:

1. centre-crop to the output's aspect (square): a 640 x 480 frame keeps its central 480 x 480, so
   nothing is stretched. Note the field of view shrinks with it (a D435's 69 x 42 degree colour
   stream keeps about 42 x 42 degrees); ``resize="stretch"`` keeps the whole view, distorted;
2. ``cv2.resize`` with ``INTER_AREA``, the area average that does not alias when shrinking;
3. BGR (OpenCV's order) to RGB.

A live source is read by a background thread that keeps only the newest frame, so a 5 Hz caller
never sees frames that waited in the driver's buffer; :meth:`Camera.read` waits for a frame newer
than the last one it returned. A video file is read frame by frame, in order.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from scaleframe.errors import ConfigError, ScaleframeError

log = logging.getLogger("scaleframe.scout_real.camera")

Resize = Literal["center-crop", "stretch"]


class CameraError(ScaleframeError):
    """The camera cannot be opened, stopped delivering frames, or delivered a broken one."""


class CameraSettingError(CameraError, ConfigError):
    """``world.camera`` names no camera there can be (a video file that does not exist): a bad
    setting, so exit code 2 as every bad input has."""


def to_model_frame(frame: Any, size: int, resize: Resize = "center-crop",
                   source: str = "camera") -> np.ndarray:
    """A BGR ``uint8 [h, w, 3]`` camera frame -> RGB ``uint8 [size, size, 3]`` (module doc)."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 \
            or frame.shape[2] != 3 or frame.shape[0] == 0 or frame.shape[1] == 0:
        shape = getattr(frame, "shape", None)
        dtype = getattr(frame, "dtype", type(frame).__name__)
        raise CameraError(f"{source} delivered a broken frame (shape {shape}, dtype {dtype}); "
                          "expected uint8 [H, W, 3] colour")
    h, w = frame.shape[:2]
    if resize == "center-crop" and h != w:
        side = min(h, w)
        top, left = (h - side) // 2, (w - side) // 2
        frame = frame[top:top + side, left:left + side]
    if frame.shape[0] != size or frame.shape[1] != size:
        frame = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))


def parse_source(source: str | int) -> str | int:
    """``4`` or ``"4"`` -> device index 4; anything else is a path (device or file) or a name."""
    if isinstance(source, int):
        return source
    text = source.strip()
    return int(text) if text.isdigit() else text


def is_live(source: str | int) -> bool:
    """Devices are live; files replay in order."""
    return isinstance(source, int) or source == "realsense" or str(source).startswith("/dev/")


class _OpenCVReader:
    def __init__(self, source: str | int) -> None:
        if isinstance(source, str) and not source.startswith("/dev/") \
                and not Path(source).exists():
            raise CameraSettingError(f"camera video file {source} does not exist; set world.camera to "
                              "a device path (/dev/video4), an index (4) or an existing file")
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"cannot open camera {source!r}: check world.camera (list devices "
                              "with `v4l2-ctl --list-devices`) and that no other program uses it")

    def read(self) -> np.ndarray | None:
        ok, frame = self._cap.read()
        return frame if ok else None

    def close(self) -> None:
        self._cap.release()


class _RealsenseReader:
    def __init__(self, timeout_s: float) -> None:
        try:
            import pyrealsense2 as rs  # optional: x86_64 wheels only
        except ImportError:
            raise ConfigError("world.camera = 'realsense' needs pyrealsense2 (x86_64 only): "
                              "pip install pyrealsense2, or use the camera's /dev/video device"
                              ) from None
        self._timeout_ms = int(timeout_s * 1000)
        self._pipeline = rs.pipeline()
        config = rs.config()
        config.enable_stream(rs.stream.color, 640, 480, rs.format.bgr8, 30)
        try:
            self._pipeline.start(config)
        except RuntimeError as exc:
            raise CameraError(f"cannot start the RealSense colour stream: {exc}") from None

    def read(self) -> np.ndarray | None:
        try:
            frames = self._pipeline.wait_for_frames(self._timeout_ms)
        except RuntimeError:
            return None
        color = frames.get_color_frame()
        return np.asanyarray(color.get_data()).copy() if color else None

    def close(self) -> None:
        self._pipeline.stop()


class Camera:
    """Frames from one source, as ``uint8 [image_size, image_size, 3]`` RGB.

    ``read`` raises :class:`CameraError` when the source stops delivering: the end of a video
    file, ``max_failures`` failed reads in a row, or no new frame for ``timeout_s``.
    ``live`` overrides whether the source is read by a background thread (default: devices yes,
    files no).
    """

    def __init__(
        self,
        source: str | int,
        image_size: int = 64,
        *,
        resize: Resize = "center-crop",
        timeout_s: float = 1.0,
        max_failures: int = 5,
        live: bool | None = None,
    ) -> None:
        self.source = parse_source(source)
        self.name = f"camera {self.source!r}"
        self.image_size = image_size
        self.resize: Resize = resize
        self.timeout_s = timeout_s
        self.max_failures = max_failures
        self.live = is_live(self.source) if live is None else live
        if self.source == "realsense":
            self._reader: _OpenCVReader | _RealsenseReader = _RealsenseReader(timeout_s)
        else:
            self._reader = _OpenCVReader(self.source)
        self.frames_read = 0
        self._closed = False
        # live mode: the grabber thread's newest frame, its sequence number and any failure
        self._cond = threading.Condition()
        self._latest: np.ndarray | None = None
        self._seq = 0
        self._returned_seq = 0
        self._failure: CameraError | None = None
        self._stop = threading.Event()
        self._grabber: threading.Thread | None = None
        if self.live:
            self._grabber = threading.Thread(target=self._grab_loop, name="scout-camera",
                                             daemon=True)
            self._grabber.start()

    def read(self) -> np.ndarray:
        """The next frame (live: the newest one not yet returned), converted for the model."""
        if self._closed:
            raise CameraError(f"{self.name} is closed")
        raw = self._read_live() if self.live else self._read_file()
        frame = to_model_frame(raw, self.image_size, self.resize, self.name)
        self.frames_read += 1
        return frame

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._grabber is not None:
            self._grabber.join(timeout=1.0)
            if self._grabber.is_alive():
                log.warning("%s: the reading thread is stuck in the driver; leaving it", self.name)
                return  # releasing under a blocked read can crash the backend
        self._reader.close()

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _read_file(self) -> Any:
        frame = self._reader.read()
        if frame is None:
            raise CameraError(f"{self.name} stopped delivering frames (end of the video after "
                              f"{self.frames_read} frames)")
        return frame

    def _read_live(self) -> Any:
        with self._cond:
            self._cond.wait_for(lambda: self._seq > self._returned_seq or self._failure is not None,
                                timeout=self.timeout_s)
            if self._seq > self._returned_seq:
                self._returned_seq = self._seq
                return self._latest
            if self._failure is not None:
                raise self._failure
        raise CameraError(f"{self.name} delivered no frame for {self.timeout_s:g} s: check the "
                          "cable and that no other program uses the camera")

    def _grab_loop(self) -> None:
        failures = 0
        while not self._stop.is_set():
            try:
                frame = self._reader.read()
            except Exception as exc:  # noqa: BLE001 - a backend error is a camera failure
                log.warning("%s: read raised %s", self.name, exc)
                frame = None
            if frame is None:
                failures += 1
                if failures >= self.max_failures:
                    with self._cond:
                        self._failure = CameraError(
                            f"{self.name} stopped delivering frames ({failures} failed reads in "
                            "a row)")
                        self._cond.notify_all()
                    return
                self._stop.wait(0.01)
                continue
            failures = 0
            with self._cond:
                self._latest = frame
                self._seq += 1
                self._cond.notify_all()
