"""Every bad input reads one line on stderr, exits 2, and leaves what was there untouched."""

from __future__ import annotations

import hashlib
import pickle
import shutil
from pathlib import Path

import pytest

from scaleframe.cli import main
from scaleframe.deployment import PACKAGED


def _snapshot(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root``: what a refused command must leave as it was."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _refused(argv: list[str], capsys, must_say: str) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert len(err) == 1, (argv, err)
    assert must_say in err[0], (argv, err[0])
    return err[0]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("keep me\n")
    return tmp_path


OUTPUT_UNDER_A_FILE = [
    ["run", "--out", "afile/run.json", "--max-steps", "1", "--quiet"],
    ["run", "--static-html", "afile/run.html", "--max-steps", "1", "--quiet"],
    ["map", "--dataset", "data/none", "--bundle", str(PACKAGED / "garden-bundle"), "--out", "afile/map.h5"],
    ["world", "show", "garden", "--out", "afile/garden.png"],
    ["data", "sheet", "data/none", "--out", "afile/sheet.png"],
    ["data", "export-vint", "data/none", "afile/vint"],
    ["train", "--dataset", "data/none", "--out", "afile/bundle"],
    ["collect", "--out", "afile/data", "--minutes", "0.1", "--quiet"],
    ["eval", "--out", "afile/table", "--trials", "1"],
    ["eval", "--out", "results", "--cache", "afile/cache", "--trials", "1"],
    ["viz", "replay", "run.json", "--static-html", "afile/replay.html"],
]


@pytest.mark.parametrize("argv", OUTPUT_UNDER_A_FILE, ids=lambda a: " ".join(a[:2]))
def test_an_output_path_under_a_regular_file_is_refused_before_any_work(workdir, capsys, argv):
    before = _snapshot(workdir)
    _refused(argv, capsys, "afile is a file, not a folder")
    assert _snapshot(workdir) == before


@pytest.mark.parametrize("argv, says", [
    (["eval", "--trials", "0", "--out", "t"], "argument --trials: 0 is less than 1"),
    (["eval", "--workers", "0", "--out", "t"], "argument --workers: 0 is less than 1"),
    (["eval", "--workers", "-4", "--out", "t"], "argument --workers: -4 is less than 1"),
    (["run", "--obstacles", "-3"], "argument --obstacles: -3 is less than 0"),
    (["run", "--max-steps", "0"], "argument --max-steps: 0 is less than 1"),
    (["run", "--start", "500,500,0", "--goal", "1,1,0", "--max-steps", "1", "--quiet"],
     "start (500, 500) lies outside the garden"),
    (["run", "--start", "1,1,0", "--goal", "1,-400,0", "--max-steps", "1", "--quiet"],
     "goal (1, -400) lies outside the garden"),
])
def test_counts_and_poses_out_of_range_are_refused(workdir, capsys, argv, says):
    before = _snapshot(workdir)
    _refused(argv, capsys, says)
    assert _snapshot(workdir) == before and not (workdir / "t").exists()


@pytest.fixture
def bundle_copy(workdir):
    copy = workdir / "bundle"
    shutil.copytree(PACKAGED / "garden-bundle", copy)
    return copy


def test_a_bundle_whose_weights_were_changed_is_refused_with_exit_2(bundle_copy, capsys):
    weights = bundle_copy / "novelty.safetensors"
    weights.write_bytes(weights.read_bytes()[:-8] + b"\0" * 8)
    before = _snapshot(bundle_copy.parent)
    _refused(["run", "--bundle", str(bundle_copy), "--max-steps", "1", "--quiet"], capsys, "sha256 mismatch")
    assert _snapshot(bundle_copy.parent) == before


def test_a_pickle_in_place_of_safetensors_is_refused_with_exit_2(bundle_copy, capsys):
    import json

    weights = bundle_copy / "value.safetensors"
    weights.write_bytes(pickle.dumps({"weight": [1.0, 2.0]}))
    manifest = json.loads((bundle_copy / "manifest.json").read_text())
    files = manifest["files"] if "files" in manifest else manifest
    files["value.safetensors"] = hashlib.sha256(weights.read_bytes()).hexdigest()
    (bundle_copy / "manifest.json").write_text(json.dumps(manifest))
    before = _snapshot(bundle_copy.parent)
    _refused(["run", "--bundle", str(bundle_copy), "--max-steps", "1", "--quiet"], capsys, "safetensors")
    assert _snapshot(bundle_copy.parent) == before
