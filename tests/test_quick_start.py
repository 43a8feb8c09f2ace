"""The command line's start: help without the heavy imports, checks before anything is built,
damaged files refused in one line, and what a run derives from its map kept for the next run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scaleframe.cli import build_parser, main

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)  # type: ignore[union-attr]


def _imported_after(argv: list[str]) -> set[str]:
    """The heavy modules imported by parsing ``argv`` (which ends in --help) in a fresh interpreter."""
    code = ("import json, sys\nfrom scaleframe.cli import main\n"
            f"code = main({json.dumps(argv)})\n"
            "print(json.dumps([code, [m for m in ('torch', 'cv2', 'mujoco') if m in sys.modules]]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    exit_code, modules = json.loads(proc.stdout.strip().splitlines()[-1])
    assert exit_code == 0, proc.stdout
    return set(modules)


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["map", "info", "--help"], ["eval", "--help"]])
def test_help_imports_neither_torch_nor_opencv_nor_mujoco(argv):
    assert _imported_after(argv) == set()


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_answers_help_with_its_usage(command, capsys):
    assert main([command, "--help"]) == 0
    assert capsys.readouterr().out.startswith(f"usage: scaleframe {command}")


def test_map_info_help_names_the_hop_the_map_module_counts():
    from scaleframe.navigation.topological_map import FAR_M

    info = build_parser()._subparsers._group_actions[0].choices["map"]  # type: ignore[union-attr]
    text = info._subparsers._group_actions[0].choices["info"].format_help()  # type: ignore[union-attr]
    assert f"over {FAR_M:g} m" in " ".join(text.split())


@pytest.mark.parametrize("argv, says", [
    (["run", "--planer", "mppi"], "scaleframe run: unrecognized argument --planer: did you mean --planner? "
                                  "(see `scaleframe run --help`)"),
    (["run", "--max-stesp=3"], "scaleframe run: unrecognized argument --max-stesp: did you mean --max-steps? "
                               "(see `scaleframe run --help`)"),
    (["map", "info", "m.h5", "--jsno"], "scaleframe map info: unrecognized argument --jsno: did you mean --json? "
                                        "(see `scaleframe map info --help`)"),
    (["--debgu", "run"], "scaleframe: unrecognized argument --debgu: did you mean --debug? (see `scaleframe --help`)"),
    (["rnu"], "did you mean run? (see `scaleframe --help`)"),
])
def test_a_misspelt_flag_is_one_line_naming_the_nearest_and_the_commands_help(argv, says, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(says), err


# -- checks before anything is built ----------------------------------------------------------

@pytest.fixture
def nothing_built(monkeypatch):
    """Building the world, loading the bundle or the map fails the test: a bad input must be
    refused before any of them."""
    from scaleframe_worlds.mujoco_scout.plugin import ScoutWorldFactory

    from scaleframe import bundle, deployment
    from scaleframe.navigation.topological_map import TopologicalMap

    def built(*args, **kwargs):
        raise AssertionError("built before the bad input was refused")

    monkeypatch.setattr(ScoutWorldFactory, "__call__", built)
    monkeypatch.setattr(bundle, "load_bundle", built)
    monkeypatch.setattr(deployment, "build_navigator", built)
    monkeypatch.setattr(TopologicalMap, "load", classmethod(built))


def _png(path: Path, size: int) -> Path:
    import cv2

    cv2.imwrite(str(path), np.zeros((size, size, 3), np.uint8))
    return path


def _bad_run_input(case: str, tmp: Path) -> list[str]:
    if case == "goal image of another size":
        return ["--goal-image", str(_png(tmp / "goal.png", 32))]
    if case == "goal image absent":
        return ["--goal-image", str(tmp / "absent.png")]
    if case == "goal image not an image":
        (tmp / "text.png").write_text("not an image")
        return ["--goal-image", str(tmp / "text.png")]
    if case == "goal pose":
        return ["--start", "1,2,3", "--goal", "4,x"]
    if case == "start pose":
        return ["--start", "nan,1"]
    if case == "map is a folder":
        return ["--map", str(tmp)]
    if case == "map is a dataset file":
        import h5py

        with h5py.File(tmp / "traj_00000.h5", "w") as f:
            f["rgb"], f["action"] = np.zeros((2, 64, 64, 3), np.uint8), np.zeros((2, 2))
        return ["--map", str(tmp / "traj_00000.h5")]
    if case == "map is not HDF5":
        (tmp / "map.h5").write_text("not a map")
        return ["--map", str(tmp / "map.h5")]
    if case == "bundle is a file":
        (tmp / "bundle").write_text("not a bundle")
        return ["--bundle", str(tmp / "bundle")]
    if case == "bundle is another folder":
        return ["--bundle", str(tmp)]
    assert case == "out is a folder"
    return ["--out", str(tmp)]


@pytest.mark.parametrize("case, says", [
    ("goal image of another size", "is 32x32, the bundle sees 64x64; resize it or render the goal at that size"),
    ("goal image absent", "absent.png: no such file"),
    ("goal image not an image", "not a readable image file"),
    ("goal pose", "--goal '4,x': expected x,y or x,y,yaw"),
    ("start pose", "--start 'nan,1': expected x,y or x,y,yaw"),
    ("out is a folder", "is a folder; give a file name"),
    ("map is a folder", "is a folder, not a map file; build one with `scaleframe map`"),
    ("map is a dataset file", "is a dataset file (it has no edges and node latents)"),
    ("map is not HDF5", "is not a map file (not HDF5)"),
    ("bundle is a file", "is a file, not a bundle folder"),
    ("bundle is another folder", "is a folder but not a bundle (no manifest.json or config.toml)"),
])
def test_a_bad_run_input_is_refused_before_the_world_bundle_or_map_is_built(case, says, tmp_path, capsys,
                                                                              nothing_built):
    assert main(["run", "--max-steps", "1", *_bad_run_input(case, tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err


def test_a_missing_gl_library_is_refused_before_the_world_is_built(monkeypatch, capsys, nothing_built):
    import ctypes
    import ctypes.util

    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)

    def absent(name, *args, **kwargs):
        raise OSError(f"{name}: cannot open shared object file")

    monkeypatch.setattr(ctypes, "CDLL", absent)
    assert main(["run", "--max-steps", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MUJOCO_GL=osmesa: the library libOSMesa.so.8 is not installed" in err[0], err
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in err[0]


# -- damaged files ----------------------------------------------------------------------------

def _truncated(source: Path, to: Path, keep: float = 0.5) -> Path:
    data = source.read_bytes()
    to.write_bytes(data[:int(len(data) * keep)])
    return to


@pytest.mark.parametrize("keep", [0.5, 0.001])
def test_a_truncated_map_is_one_line_and_exit_2_for_run_and_map_info(keep, tmp_path, capsys):
    from scaleframe.deployment import PACKAGED

    broken = _truncated(PACKAGED / "garden-map.h5", tmp_path / "map.h5", keep)
    for argv in (["run", "--map", str(broken), "--max-steps", "1", "--quiet"], ["map", "info", str(broken)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(broken) in err[0] and ("truncated" in err[0] or "not" in err[0]), err


def test_a_truncated_bundle_file_is_one_line_and_exit_2(tmp_path, capsys):
    import shutil

    from scaleframe.bundle import write_manifest
    from scaleframe.deployment import PACKAGED

    bundle = tmp_path / "bundle"
    shutil.copytree(PACKAGED / "garden-bundle", bundle)
    _truncated(bundle / "value.safetensors", bundle / "value.safetensors")
    argv = ["run", "--bundle", str(bundle), "--max-steps", "1", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "value.safetensors has been changed since training" in err[0], err
    write_manifest(bundle)  # the manifest made to agree: the weights themselves are unreadable
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "value.safetensors cannot be read as safetensors" in err[0], err
    _truncated(bundle / "dataset.json", bundle / "dataset.json")
    write_manifest(bundle)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dataset.json cannot be read" in err[0], err


def test_a_truncated_dataset_file_is_one_line_and_exit_2(tmp_path, capsys):
    from data_fixtures import ATTRS, make_trajectory

    from scaleframe.data import DatasetWriter

    with DatasetWriter(tmp_path / "data", ATTRS) as writer:
        for i in range(2):
            writer.write(make_trajectory(i, 12))
    first = sorted((tmp_path / "data").glob("traj_*.h5"))[0]
    _truncated(first, first)
    assert main(["data", "info", str(tmp_path / "data"), "--no-coverage"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and first.name in err[0] and "truncated" in err[0], err


# -- what a run keeps for the next ------------------------------------------------------------

def _line_setup():
    from navigation_stubs import frame_at
    from test_place_localization import PlaceStub, line_map

    from scaleframe.navigation.topological_map import TopologicalMap

    class Recognizer(torch.nn.Module):
        """The stub's place recognizer as a component with weights (its digest names it)."""

        def __init__(self) -> None:
            super().__init__()
            self.scale = torch.nn.Parameter(torch.ones(1))

    class Model(PlaceStub):
        described = 0

        def __init__(self) -> None:
            self.place = Recognizer()

        def describe(self, rgb):
            Model.described += len(rgb)
            return super().describe(rgb) * self.place.scale.detach()

    tmap = line_map()
    rgb = np.stack([frame_at(float(x), float(y)) for x, y in tmap.latents.tolist()])
    return Model, TopologicalMap(tmap.latents, tmap.frames, tmap.trajectory, tmap.odom, None, tmap.edges,
                                 tmap.weights, rgb=rgb,
                                 metric_pose=np.c_[tmap.latents.numpy(), np.zeros(20)].astype(np.float32))



def test_a_runs_node_descriptors_are_kept_and_served_only_to_the_same_map_and_recognizer(tmp_path):
    from scaleframe.navigation.config import NavigationConfig
    from scaleframe.navigation.navigator import Navigator
    from scaleframe.navigation.precomputed import Precomputed

    Model, tmap = _line_setup()
    cfg = NavigationConfig(belief_likelihood="place")
    said: list[str] = []
    store = Precomputed([tmp_path / "beside", tmp_path / "cache"], said.append)
    fresh = Navigator(Model(), tmap, cfg, None).place_descriptors()
    first = Navigator(Model(), tmap, cfg, None, precomputed=store).place_descriptors()
    Model.described = 0
    again = Navigator(Model(), tmap, cfg, None, precomputed=store).place_descriptors()
    assert torch.equal(first, fresh) and torch.equal(again, fresh)
    assert Model.described == 6  # only the rows checked against the kept result
    assert "computed" in said[0] and f"kept in {tmp_path / 'cache'}" in said[0] and "read from" in said[1]
    other = Model()
    with torch.no_grad():
        other.place.scale.fill_(0.5)  # another recognizer: not served the first one's descriptors
    assert torch.equal(Navigator(other, tmap, cfg, None, precomputed=store).place_descriptors(), fresh * 0.5)
    kept = sorted((tmp_path / "cache").glob("place-descriptors-*.npy"))
    assert len(kept) == 2
    for path in kept:  # kept results that no longer agree with what describes now: computed again
        np.save(path, np.load(path) + 1.0)
    said.clear()
    assert torch.equal(Navigator(Model(), tmap, cfg, None, precomputed=store).place_descriptors(), fresh)
    assert "computed" in said[0]


def test_a_cache_folder_that_cannot_be_written_only_costs_the_time(tmp_path):
    from scaleframe.navigation.config import NavigationConfig
    from scaleframe.navigation.navigator import Navigator
    from scaleframe.navigation.precomputed import Precomputed

    Model, tmap = _line_setup()
    (tmp_path / "file").write_text("a file where the cache folder would be")
    said: list[str] = []
    cfg = NavigationConfig(belief_likelihood="place")
    nav = Navigator(Model(), tmap, cfg, None, precomputed=Precomputed([tmp_path / "file" / "cache"], said.append))
    assert torch.equal(nav.place_descriptors(), Navigator(Model(), tmap, cfg, None).place_descriptors())
    assert said[0].startswith("place descriptors of the 20 map nodes: computed in") and "kept" not in said[0]


@pytest.mark.slow
def test_the_shipped_maps_precomputed_results_are_those_of_the_shipped_bundle(tmp_path, monkeypatch):
    """Rebuilding the shipped map or retraining the shipped bundle needs them made again:
    ``SCALEFRAME_CACHE_DIR=scaleframe/assets/garden-map.precomputed scaleframe run --max-steps 1``."""
    from scaleframe.config import load_config
    from scaleframe.deployment import PACKAGED, build_navigator
    from scaleframe.plugins import load_plugins

    monkeypatch.setenv("SCALEFRAME_CACHE_DIR", str(tmp_path))
    said: list[str] = []
    pm = load_plugins()
    build_navigator(load_config(pm), PACKAGED / "garden-bundle", PACKAGED / "garden-map.h5", pm,
                    progress=said.append, keep_precomputed=True)
    assert [line for line in said if "read from" in line and "garden-map.precomputed" in line] == said[2:4], said
    assert not list(tmp_path.iterdir())


def test_the_outcome_says_how_far_the_goal_still_is():
    from scaleframe.commands.run_cmd import to_go
    from scaleframe.navigation.recorder import TrialResult

    def result(final, records):
        return TrialResult("run", False, "no_progress", 3, 4.0, 0.0, 0, 0, final, records)

    along = [{"geodesic_to_goal": 33.0}, {"geodesic_to_goal": 31.04}, {"geodesic_to_goal": None}]
    assert to_go(result(28.7, along)) == "31.0 m to go along the paths (28.7 m in a straight line)"
    assert to_go(result(28.7, [])) == "28.7 m to go in a straight line"
    assert to_go(result(None, [])) == "distance to the goal unknown (the world has no ground truth)"
