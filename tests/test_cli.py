"""The command line as a user meets it: exit codes, one-line errors, JSON listing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib

import pytest
from plugin_fixtures import KNN_EXAMPLE, make_distribution

from scaleframe.cli import main


def run_cli(*args: str, pythonpath: list[str] = ()) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("SCALEFRAME_DISABLE_PLUGIN_AUTOLOAD", None)
    env["PYTHONPATH"] = os.pathsep.join([*pythonpath, env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "scaleframe.cli", *args], env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def knn_site(tmp_path):
    make_distribution(tmp_path, "scaleframe-knn-novelty", {"knn-novelty": "scaleframe_knn_novelty"})
    make_distribution(tmp_path, "broken-dist", {"broken": "broken_plugin"},
                      {"broken_plugin": "raise RuntimeError('half-installed')\n"})
    return [str(tmp_path), str(KNN_EXAMPLE)]


def test_unknown_key_exits_2_with_one_line_naming_it(capsys):
    assert main(["config", "show", "--set", "no.such.key=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no.such.key" in err[0]


def test_wrong_type_exits_2_with_one_line_naming_the_field(capsys):
    assert main(["config", "show", "--set", "seed=abc"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seed" in err[0] and "'abc'" in err[0] and "int" in err[0]


def test_bad_command_line_is_one_line_exit_2():
    proc = run_cli("plugins", "--jsn")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--jsn" in proc.stderr


def test_plugins_json_lists_a_third_party_plugin_and_survives_a_broken_one(knn_site):
    proc = run_cli("plugins", "--json", pythonpath=knn_site)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)
    knn = [r for r in rows if (r["kind"], r["name"]) == ("novelty", "knn")]
    assert knn == [{**knn[0], "plugin": "knn-novelty", "module": "scaleframe_knn_novelty"}]
    assert all({"kind", "name", "plugin", "module"} <= set(r) for r in rows)
    assert "warning" in proc.stderr and "'broken'" in proc.stderr and "half-installed" in proc.stderr


def test_third_party_component_is_selected_through_the_config(knn_site):
    proc = run_cli("config", "show", "--novelty", "knn", "--set", "novelty.k=3",
                   pythonpath=knn_site)
    assert proc.returncode == 0, proc.stderr
    assert tomllib.loads(proc.stdout)["novelty"] == {"name": "knn", "k": 3, "max_memory": 50000,
                                                     "chunk": 4096}


def test_disable_plugin_on_the_command_line(knn_site):
    proc = run_cli("--disable-plugin", "knn-novelty", "plugins", "--json", pythonpath=knn_site)
    assert proc.returncode == 0, proc.stderr
    assert not [r for r in json.loads(proc.stdout) if r["plugin"] == "knn-novelty"]


def test_pose_values_may_start_with_a_minus_sign():
    from scaleframe.cli import _join_signed_values

    argv = ["run", "--start", "-99.3,16.4,0.2", "--goal", "-82,1.1", "--seed", "-1"]
    assert _join_signed_values(argv) == ["run", "--start=-99.3,16.4,0.2", "--goal=-82,1.1", "--seed", "-1"]
