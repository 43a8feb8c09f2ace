"""One trial: reset the world, then decide, drive, judge and record until the judge ends it.

The loop is the only part that talks to the world and to observers: the navigator decides
(:mod:`scaleframe.navigation.navigator`), the judge says when the trial is over
(:mod:`scaleframe.navigation.judge`), the recorder keeps what it leaves behind
(:mod:`scaleframe.navigation.recorder`), and every observer hears the events of
:mod:`scaleframe.events` through the hook relay.

A world with ground truth (:class:`scaleframe.interfaces.EvaluationWorld`) gives the goal pose,
its goal image when none is given, and its goal radius; any other world (a real robot) needs a
goal image and is judged by the navigator's own word and the time limit.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np

from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.interfaces import EvaluationWorld, World
from scaleframe.navigation.judge import Pose, TrialJudge, Verdict
from scaleframe.navigation.navigator import Decision, Navigator
from scaleframe.navigation.recorder import TrialRecorder, TrialResult

__all__ = ["TrialResult", "run_trial"]


def _pose(info: dict[str, Any]) -> Pose | None:
    pose = info.get("pose")
    return None if pose is None else tuple(float(v) for v in pose)  # type: ignore[return-value]


def run_trial(world: World, navigator: Navigator, hook: Any, reset_options: dict[str, Any], seed: int,
              trial_id: str = "run", method: str = "scale", world_name: str = "world",
              goal_rgb: np.ndarray | None = None, record: bool = True) -> TrialResult:
    """Drive one trial; observers hear every event through ``hook`` (a pluggy hook relay)."""
    cfg = navigator.config
    started = time.time()
    obs, info = world.reset(seed=seed, options=reset_options)
    truth = isinstance(world, EvaluationWorld)
    goal_pose = world.goal if truth else None
    if goal_rgb is None:
        if goal_pose is None:
            raise ValueError("a trial needs a goal pose or a goal image")
        goal_rgb = world.render_at(goal_pose)
    navigator.reset(rate_hz=float(world.control_rate_hz))
    navigator.set_goal(goal_rgb)
    start_pose = _pose(info)
    hook.scaleframe_trial_start(event=TrialStart(
        trial_id, method, world_name, start_pose, None if goal_pose is None else tuple(goal_pose), goal_rgb,
        {k: v for k, v in reset_options.items() if k not in ("start", "goal")}, world, navigator.map,
        navigator.planned_route(obs["rgb"], limit=100_000)))

    rate = float(world.control_rate_hz)
    judge = TrialJudge(goal_pose, world.goal_radius if truth else None,
                       int(math.ceil(cfg.no_progress_s * rate)), cfg.max_steps)
    recorder = TrialRecorder(start_pose, lambda z: navigator.localizer.localize(z, None).node, record)
    verdict, t = Verdict("stopped", False), 0  # until the judge says otherwise: Ctrl-C or an error
    try:
        for t in itertools.count():
            decision = navigator.decide(obs["rgb"], obs.get("odom"))
            recorder.decided(decision)
            _tell_decision(hook, trial_id, t, decision, cfg.v_loc)
            if decision.mode == "arrived":
                verdict = judge.on_arrival()
                break
            rgb, odom = obs["rgb"], obs["odom"]
            obs, _, terminated, truncated, info = world.step(decision.action)
            pose = _pose(info)
            recorder.stepped(t, decision, odom, pose, info)
            loc = decision.localization
            hook.scaleframe_step(event=StepEvent(
                trial_id, t, t / rate, rgb, odom, decision.action, pose, None if loc.lost else loc.node,
                decision.mode, decision.route, {"value": loc.value, "geodesic_to_goal": info.get("geodesic_to_goal"),
                                                "replanned": decision.replanned, "failed_edge": decision.failed_edge,
                                                "phase": decision.phase}))
            ended = judge.after_step(t, pose, info, terminated, truncated)
            if ended is not None:
                verdict = ended
                break
    finally:
        result = recorder.result(trial_id, verdict, t + 1, goal_pose, rate, time.time() - started)
        hook.scaleframe_trial_end(event=TrialEnd(trial_id, result.success, result.reason, result.steps,
                                                 result.distance_m, result.summary()))
    return result


def _tell_decision(hook: Any, trial_id: str, t: int, decision: Decision, v_loc: float) -> None:
    """Lost (and the plan chosen) while recovering or lost without recovery; localized otherwise."""
    loc = decision.localization
    if loc.lost or decision.mode == "recover":
        hook.scaleframe_lost(event=LostEvent(trial_id, t, loc.node, loc.value, v_loc, loc.novelty,
                                             loc.novelty_threshold, loc.ground if loc.off_ground else None,
                                             loc.ground_threshold if loc.off_ground else None, loc.lost_by,
                                             loc.place_mean, loc.place_threshold))
    if decision.mode == "recover":
        step = decision.recovery
        assert step is not None
        hook.scaleframe_plan_chosen(event=PlanChosenEvent(
            trial_id, t, step.plan.codes.numpy(), step.subgoals.numpy(), step.plan.cost, step.cost_terms,
            step.plan.candidate_codes.numpy(), step.plan.candidate_costs.numpy(),
            None if step.candidate_subgoals is None else step.candidate_subgoals.numpy()))
    elif not loc.lost:
        hook.scaleframe_localized(event=LocalizedEvent(
            trial_id, t, loc.node, loc.value, decision.recovered, loc.signal, v_loc, loc.place_mean,
            loc.place_threshold, loc.novelty, loc.novelty_threshold, loc.ground, loc.ground_threshold))
