"""A trial: the judge that ends it, the recorder that counts it, and the loop, on a stub world."""

from __future__ import annotations

import numpy as np
import pytest
from navigation_stubs import StubModel, StubWorld, frame_at
from test_navigation_recovery import line_map

from scaleframe.interfaces import EvaluationWorld
from scaleframe.navigation import localization
from scaleframe.navigation.config import NavigationConfig
from scaleframe.navigation.judge import TrialJudge, Verdict
from scaleframe.navigation.localization import Localization
from scaleframe.navigation.navigator import Decision, Navigator
from scaleframe.navigation.recorder import TrialRecorder
from scaleframe.navigation.trial import run_trial
from scaleframe.plugins import load_plugins

GOAL = (9.0, 0.0, 0.0)


def judge(max_steps: int = 100) -> TrialJudge:
    return TrialJudge(GOAL, goal_radius_m=1.0, no_progress_steps=3, max_steps=max_steps)


def test_the_judge_ends_at_the_first_intervention_in_its_order():
    # a collision inside the goal radius is a collision
    assert judge().after_step(0, (9.0, 0.0, 0.0), {"collision": True}, True, False) == Verdict("collision", False)
    assert judge().after_step(0, (8.1, 0.0, 0.0), {}, True, False) == Verdict("goal", True)  # 0.9 m <= 1 m
    assert judge().after_step(0, (7.9, 0.0, 0.0), {}, False, False) is None  # 1.1 m: drive on
    assert judge().after_step(0, (0.0, 0.0, 0.0), {"left_world": True}, False, False) == Verdict("left_world", False)
    # the world's own limit ends the trial, as the navigation's does; an unexplained termination is named
    assert judge().after_step(5, (0.0, 0.0, 0.0), {}, False, True) == Verdict("time_limit", False)
    assert judge(max_steps=6).after_step(5, (0.0, 0.0, 0.0), {}, False, False) == Verdict("time_limit", False)
    assert judge().after_step(5, (0.0, 0.0, 0.0), {}, True, False) == Verdict("terminated", False)


def test_the_judge_calls_no_progress_after_its_steps_without_half_a_metre_gained():
    j = judge()
    # 8 m at step 0 (best), 7.8 at step 1 (not 0.5 m better), 7.7 at 2, then step 3 is 3 steps on
    verdicts = [j.after_step(t, (0.0, 0.0, 0.0), {"geodesic_to_goal": g}, False, False)
                for t, g in enumerate([8.0, 7.8, 7.7, 7.6])]
    assert verdicts == [None, None, None, Verdict("no_progress", False)]
    j = judge()
    assert all(j.after_step(t, None, {"geodesic_to_goal": 8.0 - t}, False, False) is None for t in range(6))


def test_an_arrival_succeeds_only_without_ground_truth():
    assert judge().on_arrival() == Verdict("arrived_elsewhere", False)
    assert TrialJudge(None, None, 3, 100).on_arrival() == Verdict("arrived", True)


def decision(mode: str, lost: bool, recovered: bool = False) -> Decision:
    return Decision(np.array([1.0, 0.0], np.float32), mode, Localization(3, -12.0 if lost else -1.0, lost, "belief"),
                    None if mode == "recover" else 4, () if mode == "recover" else (3, 4), recovered)


def test_the_recorder_counts_one_recovery_per_lost_episode_and_its_success():
    rec = TrialRecorder((0.0, 0.0, 0.0), locate=lambda z: 0)
    steps = [decision("recover", True), decision("recover", True), decision("navigate", False, recovered=True),
             decision("navigate", False), decision("recover", True)]
    poses = [(3.0, 4.0, 0.0), (3.0, 5.0, 0.0), (3.0, 6.0, 0.0), (3.0, 6.0, 0.0), (6.0, 10.0, 0.0)]
    for t, (d, pose) in enumerate(zip(steps, poses, strict=True)):
        rec.decided(d)
        rec.stepped(t, d, np.zeros(3), pose, {"geodesic_to_goal": 1.0})
    assert (rec.recoveries, rec.recovered, rec.lost_steps) == (2, 1, 3)
    assert rec.distance_m == pytest.approx(5.0 + 1.0 + 1.0 + 0.0 + 5.0)
    result = rec.result("t", Verdict("collision", False), 5, (6.0, 13.0, 0.0), rate_hz=5.0, wall_s=0.0)
    assert result.time_lost_s == pytest.approx(3 / 5.0) and result.final_distance_m == pytest.approx(3.0)
    assert [r["mode"] for r in result.records] == ["recover", "recover", "navigate", "navigate", "recover"]


def test_without_recovery_lost_frames_count_as_time_lost_but_no_recovery():
    rec = TrialRecorder(None, locate=lambda z: 0, record=False)
    for d in (decision("navigate", True), decision("navigate", True), decision("navigate", False)):
        rec.decided(d)
        rec.stepped(0, d, np.zeros(3), None, {})
    assert (rec.recoveries, rec.recovered, rec.lost_steps, rec.records) == (0, 0, 2, [])
    assert rec.distance_m == 0.0  # no ground truth, no distance


def navigator(max_steps: int = 1500) -> Navigator:
    cfg = NavigationConfig(window=2, v_reached=-1.0, max_steps=max_steps)
    return Navigator(StubModel(), line_map(), cfg, None)


def trial(world: StubWorld, nav: Navigator, start: tuple[float, float, float] = (2.0, 0.0, 0.0), **kw):
    return run_trial(world, nav, load_plugins(autoload=False).hook, {"start": start, "goal": GOAL}, 0, **kw)


def test_a_trial_along_the_map_reaches_the_goal_within_the_world_radius(monkeypatch):
    # the stub robot moves a node per frame (on a real map a node takes about 5): V's belief moves on
    # as readily here, so each step is the one the hand count below expects
    monkeypatch.setattr(localization, "BELIEF_STAY", 0.2)
    world = StubWorld()
    assert isinstance(world, EvaluationWorld)
    result = trial(world, navigator())
    # one latent unit (1 m) a step from x = 2: within 1 m of x = 9 after the step to x = 8
    assert (result.success, result.reason, result.steps) == (True, "goal", 6)
    assert result.distance_m == pytest.approx(6.0) and result.final_distance_m == pytest.approx(1.0)
    assert [r["pose"][0] for r in result.records] == [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]


def test_a_trial_stops_at_the_world_limit_before_its_own():
    result = trial(StubWorld(max_steps=3), navigator(max_steps=1500))
    assert (result.reason, result.steps) == ("time_limit", 3)
    result = trial(StubWorld(), navigator(max_steps=2))
    assert (result.reason, result.steps) == ("time_limit", 2)


def test_a_collision_ends_the_trial_where_it_happened():
    result = trial(StubWorld(collide_at=((5.0, 0.0, 0.2),)), navigator())
    assert (result.success, result.reason, result.steps) == (False, "collision", 3)
    assert result.records[-1]["pose"][0] == 5.0


class RobotWorld:
    """The stub world behind the World protocol only, as the real robot is: no ground truth."""

    control_rate_hz = 5.0

    def __init__(self) -> None:
        self._sim = StubWorld()
        self.observation_space, self.action_space = self._sim.observation_space, self._sim.action_space

    def reset(self, *, seed=None, options=None):
        obs, _ = self._sim.reset(seed=seed, options=options)
        return obs, {"pose": None, "collision": False}

    def step(self, action):
        obs, reward, _, truncated, info = self._sim.step(action)
        return obs, reward, False, truncated, {"pose": None, "collision": info["collision"]}

    def close(self) -> None:
        pass


def test_without_ground_truth_a_trial_needs_a_goal_image_and_ends_on_arrival():
    world = RobotWorld()
    assert not isinstance(world, EvaluationWorld)
    hook = load_plugins(autoload=False).hook
    with pytest.raises(ValueError, match="goal image"):
        run_trial(world, navigator(), hook, {"start": (7.0, 0.0, 0.0)}, 0)
    result = run_trial(world, navigator(), hook, {"start": (7.0, 0.0, 0.0)}, 0, goal_rgb=frame_at(9, 0))
    # at x = 9 node 9 is the goal node and V = 0 >= v_arrive: the navigator's word is the verdict
    assert (result.success, result.reason) == (True, "arrived")
    assert result.final_distance_m is None


def test_an_error_mid_trial_ends_it_stopped_for_the_observers():
    from scaleframe.hookspecs import hookimpl

    class Broken(StubWorld):
        def step(self, action):
            raise RuntimeError("a motor fault")

    class Ear:
        ends: list = []

        @hookimpl
        def scaleframe_trial_end(self, event):
            self.ends.append(event)

    pm, ear = load_plugins(autoload=False), Ear()
    pm.register(ear)
    with pytest.raises(RuntimeError, match="motor"):
        run_trial(Broken(), navigator(), pm.hook, {"start": (2.0, 0.0, 0.0), "goal": GOAL}, 0)
    assert [(e.reason, e.success, e.steps) for e in ear.ends] == [("stopped", False, 1)]
