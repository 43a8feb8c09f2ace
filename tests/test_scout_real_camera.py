"""The camera: video files read back as the simulator's frames, and clear errors when they stop."""

import cv2
import numpy as np
import pytest
from scaleframe_worlds.scout_real.camera import Camera, CameraError, to_model_frame

RED_BGR = (0, 0, 255)


def write_video(path, frames, fps=10.0):
    """Write BGR frames as an MJPG .avi (what a replay of a recorded run looks like)."""
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def solid(bgr, h=120, w=160):
    frame = np.empty((h, w, 3), np.uint8)
    frame[:] = bgr
    return frame


def test_a_pure_red_frame_comes_out_as_rgb_red(tmp_path):
    video = write_video(tmp_path / "red.avi", [solid(RED_BGR)] * 3)
    with Camera(str(video), image_size=64) as camera:
        frame = camera.read()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    r, g, b = frame.reshape(-1, 3).mean(axis=0)
    assert r > 230 and g < 20 and b < 20  # MJPG is lossy, the channel order is not


def test_frames_are_centre_cropped_to_square_then_area_resized():
    frame = solid(RED_BGR, h=120, w=160)
    frame[:, :20] = (0, 255, 0)  # the 20 columns either side fall outside the central square
    frame[:, 140:] = (255, 0, 0)
    out = to_model_frame(frame, 64)
    assert out.shape == (64, 64, 3)
    assert (out == (255, 0, 0)).all()  # exactly red: the crop removed green and blue entirely
    stretched = to_model_frame(frame, 64, resize="stretch")
    assert stretched[:, 0, 1].min() > 200 and stretched[:, -1, 2].min() > 200


def test_the_end_of_the_video_is_a_clear_error(tmp_path):
    video = write_video(tmp_path / "short.avi", [solid(RED_BGR)] * 2)
    with Camera(str(video), image_size=32) as camera:
        camera.read()
        camera.read()
        with pytest.raises(CameraError, match=r"stopped delivering frames \(end of the video "
                                              r"after 2 frames\)"):
            camera.read()


def test_a_live_source_that_stops_is_a_clear_error(tmp_path):
    # a file read like a device: the grabber thread fails at the end, read() reports it
    video = write_video(tmp_path / "live.avi", [solid(RED_BGR)] * 2)
    with Camera(str(video), image_size=32, live=True, max_failures=3, timeout_s=1.0) as camera:
        with pytest.raises(CameraError, match="stopped delivering frames.*3 failed reads"):
            for _ in range(5):
                camera.read()


@pytest.mark.parametrize(
    "frame",
    [np.zeros((48, 64), np.uint8), np.zeros((48, 64, 3), np.uint16),
     np.zeros((48, 64, 4), np.uint8), None],
    ids=["grey", "uint16", "four-channels", "none"],
)
def test_a_broken_frame_is_a_one_line_error(frame):
    with pytest.raises(CameraError, match=r"broken frame .*expected uint8 \[H, W, 3\]") as info:
        to_model_frame(frame, 64)
    assert "\n" not in str(info.value)


def test_a_missing_video_file_is_a_clear_error(tmp_path):
    with pytest.raises(CameraError, match="does not exist; set world.camera") as err:
        Camera(str(tmp_path / "nope.avi"))
    assert err.value.exit_code == 2  # a bad setting, as every bad input
