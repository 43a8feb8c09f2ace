"""What a new user meets first: gymnasium ids on import, assets that must agree, eval's plan."""

from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest

from scaleframe.cli import main
from scaleframe.deployment import PACKAGED, build_navigator, check_assets_agree
from scaleframe.errors import ConfigError
from scaleframe.navigation.topological_map import TopologicalMap


def test_import_scaleframe_registers_the_gymnasium_ids_without_importing_torch_or_mujoco():
    code = (
        "import sys, scaleframe, gymnasium\n"
        "assert 'torch' not in sys.modules and 'mujoco' not in sys.modules, 'import scaleframe is heavy'\n"
        "gymnasium.register_envs(scaleframe)\n"
        "env = gymnasium.make('scaleframe/ScoutMini-Garden-v0', scale=0.2)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(obs['rgb'].shape, obs['rgb'].dtype)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "(64, 64, 3) uint8"


def _map_file(path, **attrs) -> None:
    with h5py.File(path, "w") as f:
        for key, value in {"format_version": 1, **attrs}.items():
            f.attrs[key] = value
        f["rgb"] = np.zeros((1, 64, 64, 3), np.uint8)


@pytest.mark.parametrize("attrs, says", [
    ({"scenario": "garden", "world_seed": 0, "scale": 0.2}, "made with world.scale = 0.2, but this world has 1; "
                                                            "pass --set world.scale=0.2"),
    ({"scenario": "plaza", "world_seed": 0, "scale": 1.0}, "made with the scenario = plaza, but this world has garden"),
    ({"scenario": "garden", "world_seed": 3, "scale": 1.0}, "made with world.world_seed = 3, but this world has 0"),
])
def test_run_refuses_a_map_made_in_another_world_in_one_line(tmp_path, capsys, attrs, says):
    _map_file(tmp_path / "map.h5", **attrs)
    assert main(["run", "--map", str(tmp_path / "map.h5"), "--max-steps", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err


def test_eval_refuses_a_given_map_made_in_another_world_before_writing(tmp_path, capsys):
    _map_file(tmp_path / "map.h5", scenario="garden", world_seed=0, scale=0.2)
    out = tmp_path / "table"
    assert main(["eval", "--methods", "scale", "--scenarios", "garden", "--trials", "1", "--out", str(out),
                 "--bundle", str(PACKAGED / "garden-bundle"), "--map", str(tmp_path / "map.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "made with world.scale = 0.2, but this world has 1" in err[0], err
    assert not out.exists()


def test_bundle_map_and_world_frame_sizes_must_agree(tmp_path):
    from scaleframe.config import load_config
    from scaleframe.plugins import load_plugins

    world = load_config(load_plugins(), overrides=["world.image_size=32"])["world"]
    with pytest.raises(ConfigError, match=r"frame sizes differ \(bundle 64x64, map 64x64, world 32x32\)"):
        check_assets_agree("garden", world.config, PACKAGED / "garden-bundle", PACKAGED / "garden-map.h5")
    check_assets_agree("garden", load_config(load_plugins())["world"].config, PACKAGED / "garden-bundle",
                       PACKAGED / "garden-map.h5")  # the shipped ones agree with the default world


def test_a_swapped_novelty_estimator_is_announced_with_what_it_was_fitted_on():
    from scaleframe.config import load_config
    from scaleframe.plugins import load_plugins

    pm = load_plugins()
    config = load_config(pm, overrides=["novelty.steps=5"], selections={"novelty": "ensemble"})
    said: list[str] = []
    build_navigator(config, PACKAGED / "garden-bundle", PACKAGED / "garden-map.h5", pm, say=said.append)
    nodes = TopologicalMap.load(PACKAGED / "garden-map.h5").num_nodes
    assert len(said) == 1 and said[0].startswith("novelty: the bundle was trained with 'rnd'; 'ensemble' was "
                                                 f"fitted now on the map's {nodes} node latents"), said
    said.clear()
    build_navigator(load_config(pm), PACKAGED / "garden-bundle", PACKAGED / "garden-map.h5", pm, say=said.append)
    assert said == []


def test_eval_prints_what_it_will_make_and_asks_for_yes_before_hours_of_work(tmp_path, capsys):
    out = tmp_path / "table"
    code = main(["eval", "--methods", "scale,ving", "--scenarios", "garden", "--trials", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[0].startswith(f"eval: first makes 5 asset(s) in {out / 'assets'}, about ")
    assert [line.split()[0] for line in err[1:-1]] == ["collect", "train", "map", "train", "map"]
    assert err[-1].startswith("scaleframe: making these first takes about ") and "--yes" in err[-1]
    assert not out.exists()  # nothing made, nothing written


def test_only_scaleframe_warnings_are_reworded_and_the_global_formatter_is_restored():
    import warnings

    from scaleframe import cli

    ours = cli._format_warning("x", UserWarning, cli.__file__, 1)
    theirs = cli._format_warning("y", UserWarning, "/somewhere/else/thirdparty.py", 7)
    assert ours == "scaleframe: warning: x\n" and "thirdparty.py:7: UserWarning: y" in theirs
    before = warnings.formatwarning
    main(["plugins", "--json"])
    assert warnings.formatwarning is before


def test_bundle_weights_get_the_permissions_of_the_other_files(tmp_path):
    import os

    import torch

    from scaleframe.bundle import write_weights

    old = os.umask(0o022)
    try:
        write_weights(tmp_path / "w.safetensors", torch.nn.Linear(2, 2))
    finally:
        os.umask(old)
    assert (tmp_path / "w.safetensors").stat().st_mode & 0o777 == 0o644


def test_a_missing_gl_library_is_one_line_naming_the_packages_to_install():
    import ctypes.util
    import os

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("OSMesa is installed here: the missing-library case cannot be made")
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    proc = subprocess.run([sys.executable, "-m", "scaleframe.cli", "run", "--max-steps", "1", "--quiet"],
                          capture_output=True, text=True, timeout=120, env=env)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in err[0] and "MUJOCO_GL=egl" in err[0]


@pytest.mark.parametrize("command", [["collect", "--minutes", "1", "--out", "{tmp}/data"],
                                     ["eval", "--methods", "oracle-drive", "--scenarios", "garden", "--trials", "1",
                                      "--out", "{tmp}/eval", "--yes"]])
def test_collect_and_eval_refuse_a_missing_gl_library_before_any_work(command, tmp_path):
    import ctypes.util
    import os

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("OSMesa is installed here: the missing-library case cannot be made")
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    argv = [a.replace("{tmp}", str(tmp_path)) for a in command]
    proc = subprocess.run([sys.executable, "-m", "scaleframe.cli", *argv, "--quiet"] if command[0] == "eval" else
                          [sys.executable, "-m", "scaleframe.cli", *argv],
                          capture_output=True, text=True, timeout=120, env=env)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert "apt-get install" in err[0] and "MUJOCO_GL=egl" in err[0]
    assert not any(tmp_path.iterdir())  # nothing written
