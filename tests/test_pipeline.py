"""The whole command-line pipeline on a small world: collect, train (quick), map, run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

WORLD = ["--world", "garden", "--set", "world.scale=0.2"]


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run([sys.executable, "-m", "scaleframe.cli", *args], capture_output=True, text=True,
                          env=env, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"scaleframe {' '.join(args)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    return proc


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    data, bundle, tmap = root / "data", root / "bundle", root / "map.h5"
    cli("collect", *WORLD, "--minutes", "2", "--out", str(data), "--quiet")
    # the pipeline, not the model's quality, is under test here: a few hundred updates do
    cli("train", "--dataset", str(data), "--out", str(bundle), "--preset", "quick", "--quiet",
        "--set", "train.stage1_steps=60", "--set", "train.stage2_steps=300", "--set", "novelty.steps=100")
    out = cli("map", "--dataset", str(data), "--bundle", str(bundle), "--out", str(tmap)).stdout
    assert "nodes" in out and "edges" in out
    # the baselines, trained as briefly, for the evaluation of all four methods
    for method, steps in (("ving", "value.steps=100"), ("revind", "encoder.steps=20")):
        cli("train", "--dataset", str(data), "--out", str(root / method), "--method", method, "--preset", "quick",
            "--quiet", "--set", "train.stage1_steps=30", "--set", steps, "--set", "novelty.steps=50")
        cli("map", "--dataset", str(data), "--bundle", str(root / method), "--out", str(root / f"{method}.h5"))
    return root, bundle, tmap


EVAL = ["--scenarios", "garden", "--trials", "2", "--set", "world.scale=0.2", "--set", 'eval.difficulties=["easy"]',
        "--set", "eval.time_per_metre_s=1.0"]


def four_methods(root, bundle, tmap) -> list[str]:
    args = ["--methods", "scale,scale-norecovery,revind,ving"]
    for method in ("scale", "scale-norecovery"):
        args += ["--bundle", f"{method}={bundle}", "--map", f"{method}={tmap}"]
    for method in ("ving", "revind"):
        args += ["--bundle", f"{method}={root / method}", "--map", f"{method}={root / f'{method}.h5'}"]
    return args


def test_run_drives_a_trial_prints_what_happens_and_writes_the_trajectory(assets):
    root, bundle, tmap = assets
    out = root / "run.json"
    proc = cli("run", *WORLD, "--bundle", str(bundle), "--map", str(tmap), "--difficulty", "easy", "--seed", "3",
               "--max-steps", "40", "--out", str(out), check=False)
    assert proc.returncode in (0, 1), proc.stderr
    assert "m to go" in proc.stdout and "outcome:" in proc.stdout
    run = json.loads(out.read_text())
    assert run["outcome"]["steps"] == len(run["steps"]) or run["outcome"]["reason"] == "arrived_elsewhere"
    step = run["steps"][0]
    assert {"pose", "action", "node", "lost", "mode", "route", "plan"} <= set(step)
    assert (proc.returncode == 0) == run["outcome"]["success"]


def test_run_off_the_paths_without_recovery_and_with_another_planner(assets):
    _, bundle, tmap = assets
    # the swapped-in ensemble is fitted on the map's latents at start-up: a short fit keeps this fast
    for extra in (["--no-recovery"], ["--planner", "cem", "--novelty", "ensemble", "--set", "novelty.steps=200"]):
        proc = cli("run", *WORLD, "--bundle", str(bundle), "--map", str(tmap), "--start-off-path", "--seed", "4",
                   "--max-steps", "15", "--quiet", *extra, check=False)
        assert proc.returncode in (0, 1), proc.stderr
        assert proc.stdout.startswith("outcome:")


def test_run_refuses_bad_inputs_in_one_line(assets):
    _, bundle, tmap = assets
    for args, needle in ((["--start", "1,x"], "--start '1,x'"), (["--goal-image", "missing.png"], "missing.png"),
                         (["--set", "world.image_size=32"], "image_size")):
        proc = cli("run", *WORLD, "--bundle", str(bundle), "--map", str(tmap), *args, check=False)
        assert proc.returncode == 2, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr


def test_eval_of_four_methods_killed_and_resumed_runs_every_trial_exactly_once(assets):
    import signal
    import time

    root, bundle, tmap = assets
    out = root / "eval"
    args = ["eval", *four_methods(root, bundle, tmap), *EVAL, "--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "scaleframe.cli", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = out / "trials.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if results.is_file() and results.read_text().count("\n") >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the evaluation ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert cli(*args, check=False).returncode == 2  # an existing run is not overwritten without --resume
    cli(*args, "--resume", "--quiet")
    rows = [json.loads(line) for line in results.read_text().splitlines()]
    methods = ("scale", "scale-norecovery", "revind", "ving")
    assert sorted((r["method"], r["trial_id"]) for r in rows) == sorted(
        (m, f"garden/easy/{i:02d}") for m in methods for i in range(2))
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["methods"]) == set(methods)
    assert {"success_diff", "distance_ratio"} <= set(summary["paired"]["scale__vs__scale-norecovery"])
    table = (out / "table.md").read_text()
    assert table.startswith("# Table I") and all(name in table for name in ("ViNG", "ReViND", "SCALE w/ recovery"))
    # which world the rows ran in: the trial spec, the summary and the table say so
    assert summary["worlds"] == {"garden": {"world_seed": 0, "scale": 0.2}}
    assert json.loads((out / "trials_spec.json").read_text())["worlds"] == summary["worlds"]
    assert "World: garden, world seed 0, scale 0.2." in table.splitlines()
    assert (out / "success_by_difficulty.png").is_file() and (out / "trajectories_garden.png").is_file()


def two_methods(root, bundle, tmap) -> list[str]:
    return ["--methods", "scale,ving", "--bundle", f"scale={bundle}", "--map", f"scale={tmap}",
            "--bundle", f"ving={root / 'ving'}", "--map", f"ving={root / 'ving.h5'}"]


@pytest.fixture(scope="module")
def two_workers(assets) -> str:
    """The rows of two methods on two trials, run by two local worker processes."""
    root, bundle, tmap = assets
    cli("eval", *two_methods(root, bundle, tmap), *EVAL, "--out", str(root / "local"), "--workers", "2", "--quiet")
    return (root / "local" / "trials.jsonl").read_text()


def test_same_seed_evaluations_give_identical_rows_with_one_worker_and_with_two(assets, two_workers):
    # one worker runs the four trials one after another on its cached navigators; two workers share
    # them out: a trial that leaks state into the next one, or any unseeded draw, changes a row
    root, bundle, tmap = assets
    cli("eval", *two_methods(root, bundle, tmap), *EVAL, "--out", str(root / "one"), "--workers", "1", "--quiet")
    rows = [json.loads(line) for line in two_workers.splitlines()]
    assert len(rows) == 4 and sum(r["steps"] for r in rows) > 10  # the robots drove
    assert (root / "one" / "trials.jsonl").read_text() == two_workers


def test_ray_and_local_executors_give_the_same_trials(assets, two_workers):
    pytest.importorskip("ray", reason="Ray is the optional extra scaleframe[ray]")
    root, bundle, tmap = assets
    cli("eval", *two_methods(root, bundle, tmap), *EVAL, "--out", str(root / "ray"), "--executor", "ray",
        "--workers", "2", "--quiet")
    assert two_workers.count("\n") == 4 and (root / "ray" / "trials.jsonl").read_text() == two_workers


def test_eval_collects_trains_and_maps_what_is_missing(tmp_path):
    out, cache = tmp_path / "eval", tmp_path / "cache"
    args = ["eval", "--methods", "scale-norecovery", "--scenarios", "garden", "--trials", "1",
            "--set", "world.scale=0.2", "--set", 'eval.difficulties=["easy"]', "--set", "collect.minutes=1",
            "--set", "collect.trajectory_seconds=[10.0, 20.0]", "--train-preset", "quick",
            "--set", "train.stage1_steps=20", "--set", "train.stage2_steps=50", "--set", "novelty.steps=20",
            "--out", str(out), "--cache", str(cache), "--quiet"]
    cli(*args)
    assert len(list((cache / "data").glob("*/attrs.json"))) == 1  # one dataset folder
    assert len(list((cache / "bundles").glob("*/manifest.json"))) == 1 and len(list((cache / "maps").glob("*.h5"))) == 1
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert [(r["method"], r["trial_id"]) for r in rows] == [("scale-norecovery", "garden/easy/00")]
