"""Same config, same seed, same steps: a run repeats exactly in one process, on the shipped garden
bundle and map (the evaluation's rows with one worker and with two: tests/test_pipeline.py)."""

from __future__ import annotations

import json

import pytest

from scaleframe.cli import main

pytestmark = pytest.mark.slow


def test_same_seed_runs_give_identical_steps(tmp_path, capsys):
    runs = []
    for name in ("a", "b"):
        code = main(["run", "--seed", "2", "--max-steps", "12", "--quiet", "--out", str(tmp_path / f"{name}.json")])
        assert code in (0, 1)
        runs.append(json.loads((tmp_path / f"{name}.json").read_text()))
    capsys.readouterr()
    assert len(runs[0]["steps"]) == 12 and runs[0]["steps"][-1]["pose"] != runs[0]["steps"][0]["pose"]
    assert runs[0]["steps"] == runs[1]["steps"]
    outcome = [{k: v for k, v in r["outcome"].items() if k != "wall_s"} for r in runs]  # wall_s: a time taken
    assert outcome[0] == outcome[1]
