"""Evaluation: fixed trials, metrics and the paired comparison, on values checkable by hand."""

from __future__ import annotations

import numpy as np
import pytest

from scaleframe.evaluation.config import EvalConfig
from scaleframe.evaluation.metrics import paired, spl, summarize, wilson
from scaleframe.evaluation.report import table_markdown
from scaleframe.evaluation.trials import condition_schedule, make_trials


def test_wilson_interval_and_spl_match_hand_computed_values():
    lo, hi = wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
    assert spl(True, 20.0, 25.0) == pytest.approx(0.8) and spl(True, 20.0, 15.0) == 1.0
    assert spl(False, 20.0, 20.0) == 0.0


def rows(method: str, successes: list[bool], distances: list[float]) -> list[dict]:
    return [{"method": method, "trial_id": f"garden/easy/{i:02d}", "scenario": "garden", "difficulty": "easy",
             "success": s, "distance_until_intervention_m": d, "spl": float(s)}
            for i, (s, d) in enumerate(zip(successes, distances, strict=True))]


def test_paired_comparison_uses_shared_trials_and_brackets_the_point_estimate():
    a = rows("a", [True, True, True, False, True, True], [30, 40, 35, 10, 50, 45])
    b = rows("b", [False, True, False, False, True, False], [10, 40, 12, 8, 50, 20])
    result = paired(a + b, "a", "b", resamples=2000, seed=0)
    assert result is not None and result["trials"] == 6
    diff = result["success_diff"]
    assert diff["mean"] == pytest.approx(3 / 6)
    assert diff["lo"] <= diff["mean"] <= diff["hi"] and diff["lo"] > 0
    ratio = result["distance_ratio"]
    assert ratio["mean"] == pytest.approx(210 / 140) and ratio["lo"] > 1.0
    assert paired(a + b, "a", "b", 2000, 0) == result  # seeded
    summary = summarize(a + b)
    assert summary["a"]["success_rate"] == pytest.approx(5 / 6)
    assert summary["a"]["cells"]["garden/easy"] == {"success": 5, "trials": 6}
    table = table_markdown(summary, ["a", "b"], ["garden"], ["easy"], "T")
    assert "| a | 5/6 | 0.83 | 35.0 | 0.83 |" in table


def test_a_row_run_without_recovery_says_so_in_the_table():
    from scaleframe.evaluation.report import display_name

    off = [r | {"recovery": False} for r in rows("scale", [True], [10.0])]
    assert summarize(off)["scale"]["recovery"] is False
    assert display_name("scale", summarize(off)["scale"]) == "SCALE w/o recovery"
    assert display_name("scale", summarize(rows("scale", [True], [10.0]))["scale"]) == "SCALE w/ recovery"
    assert display_name("oracle-goal", {"recovery": False}).endswith(", recovery off")
    assert display_name("ving", {"recovery": False}) == "ViNG"  # never recovers: nothing to say
    assert display_name("scale-norecovery", {"recovery": False}) == "SCALE w/o recovery"


def test_condition_schedule_has_exact_shares_in_a_seeded_order():
    cfg = EvalConfig(share_unseen_lighting=0.2, share_obstacles=0.2, share_active_init=0.2)
    s = condition_schedule(10, cfg, np.random.default_rng(0))
    assert sorted(s) == sorted(["unseen_lighting"] * 2 + ["obstacles"] * 2 + ["active_init"] * 2 + ["nominal"] * 4)
    assert s == condition_schedule(10, cfg, np.random.default_rng(0))


@pytest.mark.slow
def test_trials_are_fixed_by_the_seed_and_carry_their_conditions():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    world = ScoutMiniEnv("garden", scale=0.3)
    cfg = EvalConfig(trials=5, share_unseen_lighting=0.2, share_obstacles=0.2, share_active_init=0.2)
    trials = make_trials(world, "garden", cfg, "easy")
    assert trials == make_trials(world, "garden", cfg, "easy")
    assert trials != make_trials(world, "garden", cfg.model_copy(update={"seed": 1}), "easy")
    lo, hi = 10 * 0.3, 50 * 0.3
    by = {t.condition: t for t in trials}
    assert set(by) == {"nominal", "unseen_lighting", "obstacles", "active_init"}
    for t in trials:
        assert lo <= t.route_length_m <= hi and t.slip == cfg.slip
        assert t.max_steps == int(np.ceil((3.0 * t.route_length_m + 60.0) * 5.0))
    assert by["unseen_lighting"].lighting in cfg.unseen_lighting and by["obstacles"].obstacles == cfg.obstacles
    assert not world.grid.on_path(by["active_init"].start) and world.grid.is_free(by["active_init"].start)
    assert by["nominal"].lighting is None and by["nominal"].obstacles == 0
    world.close()


@pytest.mark.slow
def test_spec_2_draws_a_trial_again_until_the_data_saw_its_goal_and_keeps_the_rest():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    from scaleframe.evaluation.trials import seen

    world = ScoutMiniEnv("garden", scale=0.3)
    cfg = EvalConfig(trials=5, share_unseen_lighting=0.2, share_obstacles=0.2, share_active_init=0.2)
    v1 = make_trials(world, "garden", cfg, "easy")
    # data facing every way on every path cell, except around the goal of trial 3
    rows, cols = np.nonzero(world.grid.paths)
    xy = world.grid.to_world(rows, cols)
    xy = xy[np.hypot(*(xy - np.asarray(v1[3].goal[:2])).T) > 3.0]
    poses = np.concatenate([np.c_[xy, np.full(len(xy), yaw)] for yaw in np.linspace(-np.pi, np.pi, 16, endpoint=False)])
    v2 = make_trials(world, "garden", cfg, "easy", data_poses=poses)
    assert [t.condition for t in v2] == [t.condition for t in v1]  # the conditions stay where they were
    assert [v2[i] == v1[i] for i in range(5)] == [True, True, True, False, True]
    assert all(seen(poses, t.goal, cfg.goal_seen_m, cfg.goal_seen_rad) for t in v2)
    assert not seen(poses, v1[3].goal, 1.0, 0.5)
    assert v2 == make_trials(world, "garden", cfg, "easy", data_poses=poses)  # still fixed by the seed
    # spec 1 on request: no check
    assert make_trials(world, "garden", cfg.model_copy(update={"goal_seen_m": 0.0}), "easy", data_poses=poses) == v1
    world.close()


def test_the_lost_figures_say_when_the_robot_was_lost_and_where_its_lost_spells_ended():
    from types import SimpleNamespace

    from scaleframe.evaluation.metrics import summarize
    from scaleframe.evaluation.report import table_markdown
    from scaleframe.evaluation.runner import lost_diagnostics

    tmap = SimpleNamespace(gt_pose=np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]))
    # the robot starts 5 m from both nodes (off the map), is lost there for 2 frames, localizes at
    # node 1 while at x=9 (right place); then lost on the map at x=9 for 1 frame, localized at node 0
    # (10 m off: the wrong place); lost again at the end
    poses = [[6.0, 0.0, 0.0], [9.0, 0.0, 0.0], [9.0, 0.0, 0.0], [9.0, 0.0, 0.0], [9.0, 0.0, 0.0], [9.0, 0.0, 0.0]]
    records = [{"mode": "recover", "lost": True, "node": None, "pose": poses[0]},
               {"mode": "recover", "lost": True, "node": None, "pose": poses[1]},
               {"mode": "navigate", "lost": False, "node": 1, "pose": poses[2]},
               {"mode": "recover", "lost": True, "node": None, "pose": poses[3]},
               {"mode": "navigate", "lost": False, "node": 0, "pose": poses[4]},
               {"mode": "navigate", "lost": True, "node": 1, "pose": poses[5]}]
    figures = lost_diagnostics(tmap, records, [5.0, 0.0, 0.0], rate_hz=5.0)
    assert figures == {"off_map_frames": 2, "off_map_lost": 2, "on_map_frames": 4, "on_map_lost": 2,
                       "lost_spells": 3, "lost_spells_right_place": 1, "lost_spell_s": [0.4, 0.2, 0.2]}
    assert lost_diagnostics(SimpleNamespace(gt_pose=None), records, None, 5.0)["lost_spells"] is None

    row = {"method": "scale", "trial_id": "garden/easy/00", "scenario": "garden", "difficulty": "easy",
           "condition": "active_init", "success": False, "distance_until_intervention_m": 1.0, "spl": 0.0, **figures}
    lost = summarize([row])["scale"]["lost"]
    assert lost["active_init"]["off_map_lost_share"] == 1.0 and lost["all"]["on_map_lost_share"] == 0.5
    assert lost["all"]["right_place_share"] == 1 / 3 and lost["all"]["median_lost_s"] == 0.2
    table = table_markdown(summarize([row]), ["scale"], ["garden"], ["easy"], "t")
    assert "| SCALE w/ recovery | active_init | 1.00 (2/2) | 0.50 (2/4) | 3 | 0.33 (1/3) | 0.2 |" in table
