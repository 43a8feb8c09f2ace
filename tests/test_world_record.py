"""Which world a result belongs to: trial specs, summaries and tables record it, and every command
that takes a map, bundle or trial spec refuses one of another world in one line (exit 2), while a
file written before files recorded it still loads and says what is unknown."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from scaleframe.cli import main
from scaleframe.config import load_config
from scaleframe.evaluation.config import EvalConfig
from scaleframe.evaluation.report import table_markdown
from scaleframe.evaluation.sweep import keep_trial_spec, trial_spec_document, world_settings
from scaleframe.evaluation.trials import TrialSpec
from scaleframe.navigation.topological_map import STEP, TopologicalMap
from scaleframe.plugins import load_plugins


def _chain_map(path: Path, **attrs: object) -> Path:
    """A map of 11 nodes 1 m apart along x (ground truth = odometry), driven both ways."""
    n = 11
    pose = np.zeros((n, 3), np.float32)
    pose[:, 0] = np.arange(n)
    edges = np.array([(i, i + 1) for i in range(n - 1)] + [(i + 1, i) for i in range(n - 1)], np.int64)
    TopologicalMap(torch.zeros(n, 4), np.arange(n), np.zeros(n, np.int64), pose, pose.copy(), edges,
                   np.ones(len(edges), np.float32), attrs=dict(attrs),
                   kinds=np.full(len(edges), STEP, np.uint8)).save(path)
    return path


def _trial(scenario: str = "garden") -> dict:
    return TrialSpec(f"{scenario}/easy/00", scenario, "easy", 0, 0, "nominal", (1.0, 0.0, 0.0), (9.0, 0.0, 0.0),
                     8.0, None, 0.0, 0, 100).to_dict()


def _spec(path: Path, worlds: dict | None, scenario: str = "garden") -> Path:
    """A trial spec as ``scaleframe eval`` writes it (``worlds`` None: as one written before specs
    recorded their world)."""
    doc: dict = {"version": 1, "trials": [_trial(scenario)]}
    if worlds is not None:
        doc["worlds"] = worlds
    path.write_text(json.dumps(doc))
    return path


GARDEN = {"scenario": "garden", "world_seed": 0, "scale": 1.0}


def test_map_info_refuses_trials_drawn_for_another_world_seed_in_one_line(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", **GARDEN)
    spec = _spec(tmp_path / "trials_spec.json", {"garden": {"world_seed": 7, "scale": 1.0}})
    assert main(["map", "info", str(tmap), "--trials", str(spec)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "was drawn with world.world_seed = 7, but the map was built in a world with 0" in err[0]
    assert captured.out == ""  # no figures of the wrong layout


def test_map_info_refuses_trials_drawn_at_another_scale_or_only_of_another_scenario(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", **GARDEN)
    scaled = _spec(tmp_path / "scaled.json", {"garden": {"world_seed": 0, "scale": 0.2}})
    assert main(["map", "info", str(tmap), "--trials", str(scaled)]) == 2
    assert "world.scale = 0.2, but the map was built in a world with 1" in capsys.readouterr().err
    plaza = _spec(tmp_path / "plaza.json", {"plaza": {"world_seed": 0, "scale": 1.0}}, scenario="plaza")
    assert main(["map", "info", str(tmap), "--trials", str(plaza)]) == 2
    assert "holds no trial of garden (the spec holds trials of: plaza)" in capsys.readouterr().err


def test_map_info_with_trials_of_its_own_world_reports_the_world_and_no_note(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", **GARDEN)
    spec = _spec(tmp_path / "trials_spec.json", {"garden": {"world_seed": 0, "scale": 1.0}})
    assert main(["map", "info", str(tmap), "--trials", str(spec), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["world"] == GARDEN
    assert info["trials"]["count"] == 1 and info["trials"]["world"] == {"scenario": "garden", "world_seed": 0,
                                                                         "scale": 1.0}
    assert "world_unknown" not in info["trials"]
    assert main(["map", "info", str(tmap), "--trials", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "world: garden, world seed 0, scale 1\n" in out and "note:" not in out


def test_map_info_reads_an_old_trial_spec_and_says_its_world_is_unknown(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", **GARDEN)
    bare = tmp_path / "old_spec.json"
    bare.write_text(json.dumps([_trial()]))  # version 1: a bare list of trials
    for spec in (bare, _spec(tmp_path / "v2_spec.json", None)):
        assert main(["map", "info", str(tmap), "--trials", str(spec)]) == 0
        out = capsys.readouterr().out
        assert f"note: {spec} records no world settings (written before trial specs did): whether the trials " \
               "were drawn in the map's world is unknown" in out
        assert "trial routes: 0 of 1 with a hop" in out


def test_map_info_of_an_old_map_says_which_world_settings_it_does_not_record(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", scenario="garden")  # a map built before maps recorded seed and scale
    spec = _spec(tmp_path / "trials_spec.json", {"garden": {"world_seed": 7, "scale": 1.0}})
    assert main(["map", "info", str(tmap), "--trials", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "world: garden, world seed unknown, scale unknown (not recorded" in out
    assert "the map does not record its world seed and scale" in out


def test_world_show_refuses_a_trial_spec_of_another_world_and_notes_an_old_one(tmp_path, capsys):
    out = tmp_path / "garden.png"
    other = _spec(tmp_path / "other.json", {"garden": {"world_seed": 3, "scale": 0.2}})
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2", "--trials",
                 str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was drawn with world.world_seed = 3, but this world has 0; pass --set " \
                             "world.world_seed=3" in err[0]
    assert not out.exists()
    old = _spec(tmp_path / "old.json", None)
    assert main(["world", "show", "garden", "--out", str(out), "--set", "world.scale=0.2", "--trials",
                 str(old)]) == 0
    assert "records no world settings" in capsys.readouterr().err and out.exists()


def test_eval_refuses_a_bundle_given_alone_that_was_trained_in_another_world(tmp_path, capsys):
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "dataset.json").write_text(json.dumps({"scenario": "garden", "world_seed": 3, "scale": 1.0}))
    out = tmp_path / "table"
    assert main(["eval", "--methods", "scale", "--scenarios", "garden", "--trials", "1", "--out", str(out),
                 "--bundle", str(bundle)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"bundle {bundle} was made with world.world_seed = 3, but this world has 0" in err[0]
    assert not out.exists()


def test_eval_refuses_to_resume_trials_drawn_in_another_world_before_any_work(tmp_path, capsys):
    out = tmp_path / "table"
    out.mkdir()
    spec = _spec(out / "trials_spec.json", {"garden": {"world_seed": 5, "scale": 1.0}})
    before = spec.read_text()
    assert main(["eval", "--methods", "scale", "--scenarios", "garden", "--trials", "1", "--out", str(out),
                 "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds trials drawn in another world (garden: world.world_seed = 5, these settings " \
                             "give 0); pass --set world.world_seed=5" in err[0], err
    assert spec.read_text() == before and sorted(p.name for p in out.iterdir()) == ["trials_spec.json"]


def _garden_settings(*overrides: str):
    return load_config(load_plugins(), overrides=list(overrides))["world"].config


def test_a_trial_spec_records_each_scenarios_world_and_an_old_one_still_resumes(tmp_path):
    specs = [TrialSpec.from_dict(_trial())]
    doc = trial_spec_document(specs, EvalConfig(), {}, {"garden": _garden_settings("world.world_seed=4")})
    assert doc["worlds"] == {"garden": {"world_seed": 4, "scale": 1.0}}
    old = {k: v for k, v in doc.items() if k != "worlds"}
    (tmp_path / "trials_spec.json").write_text(json.dumps(old))
    keep_trial_spec(tmp_path, specs, resume=True, doc=doc)  # same trials: resumes, and now records the world
    assert json.loads((tmp_path / "trials_spec.json").read_text())["worlds"] == doc["worlds"]


def test_a_table_says_which_world_each_scenario_ran_in():
    summary: dict = {}  # the world line comes before any row
    worlds = world_settings({"garden": _garden_settings("world.world_seed=2", "world.scale=0.5")})
    table = table_markdown(summary, ["a"], ["garden"], ["easy"], "T", 2, worlds)
    assert "World: garden, world seed 2, scale 0.5." in table.splitlines()
    old = table_markdown(summary, ["a"], ["garden"], ["easy"], "T", 2)
    assert "World: garden, world seed and scale not recorded." in old.splitlines()


def test_viz_replay_refuses_a_map_made_in_another_world_than_the_run(tmp_path, capsys):
    tmap = _chain_map(tmp_path / "map.h5", scenario="garden", world_seed=9, scale=1.0)
    run = tmp_path / "run.json"
    run.write_text(json.dumps({"world": {"name": "garden", "world_seed": 0, "scale": 1.0}, "map": str(tmap),
                               "steps": []}))
    page = tmp_path / "run.html"
    assert main(["viz", "replay", str(run), "--static-html", str(page)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"map {tmap} was made with world.world_seed = 9, but run {run} ran in a world " \
                             "with 0" in err[0]
    assert not page.exists()


def test_map_and_diagnose_refuse_a_bundle_of_another_world_than_the_dataset(tmp_path, capsys):
    from data_fixtures import ATTRS, make_trajectory

    from scaleframe.data.writer import DatasetWriter
    from scaleframe.deployment import PACKAGED

    data = tmp_path / "data"  # a dataset collected in the garden of world seed 6
    with DatasetWriter(data, {**ATTRS, "image_size": [64, 64], "world_seed": 6, "scale": 1.0}) as writer:
        writer.write(make_trajectory(0, 12, size=64))
    out = tmp_path / "map.h5"
    assert main(["map", "--dataset", str(data), "--bundle", str(PACKAGED / "garden-bundle"), "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was made with world.world_seed = 0, but dataset" in err[0] and \
        "was collected with 6" in err[0]
    assert not out.exists()
    assert main(["diagnose", "--bundle", str(PACKAGED / "garden-bundle"), "--dataset", str(data)]) == 2
    assert "was collected with 6" in capsys.readouterr().err


