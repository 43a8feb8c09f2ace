"""`scaleframe data info | sheet | export-vint` on a small dataset, and their one-line errors."""

from __future__ import annotations

import json
import pickle

import cv2
import numpy as np
from data_fixtures import ATTRS, make_trajectory

from scaleframe.cli import main
from scaleframe.data import DatasetWriter


def small_dataset(path):
    with DatasetWriter(path, {**ATTRS, "image_size": [16, 16]}) as w:
        for i in range(4):
            w.write(make_trajectory(i, 25, 16, ["morning", "afternoon"][i % 2], collide_at_end=i == 2))
    return path


def test_info_json_counts_trajectories_minutes_lighting_and_collisions(tmp_path, capsys):
    path = small_dataset(tmp_path / "d")
    assert main(["data", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["trajectories"] == 4 and info["frames"] == 100
    assert info["minutes"] == round(100 / 5 / 60, 2)
    assert info["lighting"] == {"morning": {"trajectories": 2, "frames": 50},
                                "afternoon": {"trajectories": 2, "frames": 50}}
    assert info["trajectories_ending_in_collision"] == 1
    assert info["path_length_m"] == round(4 * 24 * 0.2, 1)  # odometry steps of 0.2 m
    assert info["interrupted"] == []  # no trajectory was cut short mid-write


def test_sheet_writes_a_png_with_the_frames(tmp_path):
    path = small_dataset(tmp_path / "d")
    out = tmp_path / "sheet.png"
    assert main(["data", "sheet", str(path), "--out", str(out), "--columns", "5", "--rows", "2"]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (2 * (128 + 14), 5 * 128, 3) and img.std() > 10


def test_export_vint_writes_frames_and_odometry_per_trajectory(tmp_path):
    path = small_dataset(tmp_path / "d")
    assert main(["data", "export-vint", str(path), str(tmp_path / "vint")]) == 0
    folders = sorted((tmp_path / "vint").iterdir())
    assert [f.name for f in folders] == [f"garden_traj_{i:05d}" for i in range(4)]
    assert len(list(folders[1].glob("*.jpg"))) == 25 and (folders[1] / "24.jpg").exists()
    with open(folders[1] / "traj_data.pkl", "rb") as f:
        data = pickle.load(f)  # our own export, written a moment ago
    assert data["position"].shape == (25, 2) and data["yaw"].shape == (25,)
    np.testing.assert_allclose(data["position"][:, 0], np.arange(25) * 0.2, atol=1e-6)


def test_bad_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert main(["data", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.h5" in err[0]
