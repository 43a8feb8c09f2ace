"""`scaleframe train` and `scaleframe diagnose` on a dataset folder, end to end through the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_train_quick import LENGTH, SIZE, moving_pattern_dataset

from scaleframe.cli import main
from scaleframe.data import DatasetWriter, Trajectory

ATTRS = {"scenario": "garden", "world_seed": 0, "rate_hz": 5.0, "image_size": [SIZE, SIZE],
         "camera_fov_deg": 69.0, "v_max": 3.0, "w_max": 2.52}
FAST = ["--set", "train.stage1_steps=20", "--set", "train.stage2_steps=60", "--set", "novelty.steps=20",
        "--set", f"encoder.image_size={SIZE}", "--set", "train.tensorboard=false",
        "--set", "train.novelty_frames=4"]


@pytest.fixture
def dataset_file(tmp_path):
    ds = moving_pattern_dataset(n_traj=3)
    path = tmp_path / "garden"
    with DatasetWriter(path, ATTRS) as writer:
        for i, info in enumerate(ds.trajectories):
            s = slice(info.start, info.start + info.length)
            writer.write(Trajectory(index=i, rgb=ds.rgb[s], odom=ds.odom[s], action=ds.actions[s],
                                    collision=ds.collisions[s], time=np.arange(LENGTH) / 5.0,
                                    gt_pose=np.zeros((LENGTH, 3)), lighting=info.lighting, seed=i))
    return path


@pytest.mark.slow
def test_train_then_diagnose_from_the_command_line(dataset_file, tmp_path, capsys):
    out = tmp_path / "bundles" / "garden"
    args = ["train", "--dataset", str(dataset_file), "--out", str(out), "--preset", "quick", "--quiet", *FAST]
    assert main(args) == 0
    assert "bundle written to" in capsys.readouterr().out
    assert main(args) == 2  # the folder holds a run now: --resume or --force
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    capsys.readouterr()
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 <= metrics["diagnostics"]["novelty_auroc_dusk"] <= 1.0  # the world rendered the unseen sets
    assert main(["diagnose", "--bundle", str(out), "--dataset", str(dataset_file), "--render-unseen", "4",
                 "--novelty-plugins", "--novelty-steps", "20"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["data"] == "1 held-out trajectories" and "value_spearman" in report["metrics"]
    assert {"novelty_auroc", "novelty_auroc_obstacles", "novelty_auroc_unvisited"} <= set(report["metrics"])
    assert set(report["novelty_plugins"]) == {"rnd", "ensemble", "cvae"}
    # diagnose reads the configuration like every other command: V_loc judges the negatives
    assert main(["diagnose", "--bundle", str(out), "--dataset", str(dataset_file), "--render-unseen", "0",
                 "--set", "navigation.v_loc=-1000", "--json"]) == 0
    strict = json.loads(capsys.readouterr().out)
    assert strict["v_loc"] == -1000 and strict["metrics"]["negatives_below_v_loc"] == 0.0
    # with a map: place recognition, localization along the held-out trajectory, lost detection
    tmap = tmp_path / "garden.h5"
    assert main(["map", "--dataset", str(dataset_file), "--bundle", str(out), "--out", str(tmap)]) == 0
    capsys.readouterr()
    assert main(["diagnose", "--bundle", str(out), "--dataset", str(dataset_file), "--render-unseen", "4",
                 "--map", str(tmap), "--json", str(tmp_path / "report.json")]) == 0
    placed = json.loads(capsys.readouterr().out)
    assert json.loads((tmp_path / "report.json").read_text()) == placed  # --json FILE: the same report there
    figures = placed["metrics"]
    assert {"place_nodes_recall", "lost_auroc", "lost_auroc_dusk", "lost_threshold"} <= set(figures)
    assert figures["localization_frames"] == LENGTH and 0.0 <= figures["localization_share"] <= 1.0
    assert placed["localization"].startswith("bayes, place likelihood") and "lost_auroc" in placed["pass"]


def test_diagnose_refuses_a_missing_bundle_in_one_line(dataset_file, tmp_path, capsys):
    assert main(["diagnose", "--bundle", str(tmp_path / "none"), "--dataset", str(dataset_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "does not exist" in err and "\n" not in err


def test_diagnose_refuses_a_report_file_in_a_missing_folder_before_it_starts(dataset_file, tmp_path, capsys):
    assert main(["diagnose", "--bundle", str(tmp_path / "none"), "--dataset", str(dataset_file),
                 "--json", str(tmp_path / "no" / "report.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--json" in err and "does not exist" in err and "\n" not in err
