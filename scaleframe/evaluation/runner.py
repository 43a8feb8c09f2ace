"""Running trials for methods, in this process, in worker processes, or as Ray tasks.

A worker keeps one world per scenario and one navigator per (method, scenario), so a worker
builds each once. Every trial is deterministic from its spec (world reset seed, recovery planner
seed), so any executor and any number of workers give the same rows; rows carry no wall-clock
time (that goes to ``timing``) and the results file is written sorted at the end.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scaleframe.evaluation.metrics import spl
from scaleframe.evaluation.trials import TrialSpec
from scaleframe.hookspecs import hookimpl

if TYPE_CHECKING:
    from scaleframe.navigation.topological_map import TopologicalMap


@dataclass(frozen=True)
class Task:
    """One trial for one method, with everything a fresh process needs to run it.

    ``method`` is the row's name: the method's, or the label it was given (``--methods
    LABEL=METHOD``, e.g. the same method on another map); ``component`` the method component
    run under that label (empty: ``method`` itself).
    """

    method: str
    spec: TrialSpec
    bundle: str
    map: str
    overrides: tuple[str, ...]  # --set items of the evaluation (world scale, recovery weights, ...)
    disabled: tuple[str, ...] = ()
    component: str = ""

    @property
    def key(self) -> tuple[str, str]:
        return self.method, self.spec.trial_id

    @property
    def method_name(self) -> str:
        """The method component this task runs."""
        return self.component or self.method


class TrialStartRoute:
    """Keeps the last trial's start: the route planned from the start to the goal node, and the
    start pose (a hook observer, registered by :class:`TrialRunner`)."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.route: tuple[int, ...] = ()
        self.start_pose: tuple[float, float, float] | None = None

    @hookimpl
    def scaleframe_trial_start(self, event: Any) -> None:
        self.route, self.start_pose = tuple(event.route), event.start_pose


class TrialRunner:
    """Runs tasks; caches worlds and navigators between them."""

    def __init__(self, disabled: tuple[str, ...] = ()) -> None:
        from scaleframe.plugins import load_plugins

        self.pm = load_plugins(disabled=disabled)
        self.worlds: dict[tuple[str, tuple[str, ...]], Any] = {}
        self.navigators: dict[tuple[str, str, str, str, tuple[str, ...]], Any] = {}
        self.start = TrialStartRoute()
        self.pm.register(self.start, name="evaluation-trial-start")

    def _config(self, task: Task) -> Any:
        from scaleframe.config import load_config

        return load_config(self.pm, overrides=list(task.overrides),
                           selections={"method": task.method_name, "world": task.spec.scenario})

    def run(self, task: Task) -> tuple[dict[str, Any], float]:
        from scaleframe.deployment import build_navigator
        from scaleframe.evaluation.oracles import diagnostic_settings
        from scaleframe.navigation.trial import run_trial

        config = self._config(task)
        wkey = (task.spec.scenario, task.overrides)
        if wkey not in self.worlds:
            self.worlds[wkey] = config.build("world")
        world = self.worlds[wkey]
        nkey = (task.method, task.spec.scenario, task.bundle, task.map, task.overrides)
        if nkey not in self.navigators:  # an oracle keeps the world it reads: the one of this scenario
            self.navigators[nkey] = build_navigator(config, Path(task.bundle), Path(task.map), self.pm, world=world,
                                                    world_name=task.spec.scenario)[0]
        navigator = self.navigators[nkey]
        navigator.config = config.core.navigation.model_copy(update={"max_steps": task.spec.max_steps})
        started = time.time()
        self.start.clear()
        result = run_trial(world, navigator, self.pm.hook, task.spec.reset_options(), task.spec.seed,
                           trial_id=task.spec.trial_id, method=task.method, world_name=task.spec.scenario)
        diagnostic = diagnostic_settings(config)
        extra: dict[str, Any] = {"component": task.method_name,
                                 # the local controller the row drove with (oracle-drive drives itself)
                                 "controller": config["controller"].name if "controller" in config and (
                                     diagnostic is None or diagnostic.diagnostic != "drive") else None,
                                 "diagnostic": None if diagnostic is None else diagnostic.diagnostic,
                                 "recovery": navigator.recovery is not None}
        extra |= map_diagnostics(navigator.map, result.records, self.start.start_pose, self.start.route,
                                 navigator.goal_node, task.spec.goal)
        extra |= lost_diagnostics(navigator.map, result.records, self.start.start_pose, navigator.rate_hz)
        extra |= navigator.notes()
        return trial_row(task, result, extra), time.time() - started


#: a frame is localized at the right place when its node lies this near the robot (m, ground truth)
RIGHT_PLACE_M = 3.0


def frame_poses(records: list[dict[str, Any]], start_pose: Any) -> list[Any]:
    """The true pose each recorded decision's frame was taken at: the start, then where the step
    before ended."""
    return [start_pose, *[r["pose"] for r in records[:-1]]][:len(records)]


def map_diagnostics(tmap: TopologicalMap, records: list[dict[str, Any]], start_pose: Any, start_route: Sequence[int],
                    goal_node: int | None, goal: Any) -> dict[str, Any]:
    """Per trial, where the map has ground-truth node poses (``gt_pose``), for every method:

    - ``right_place_share``: the share of frames whose node was used to drive (not recovering)
      and lies within :data:`RIGHT_PLACE_M` of where the robot was when the frame was taken;
    - ``route_longest_hop_m``: the longest edge, by ground truth, of the route planned at the start
      (start node to goal node), and ``route_reaches_goal``: whether that route ends at the goal node;
    - ``goal_node_m``: how far the goal node used lies from the goal pose.

    All None without ``gt_pose``.
    """
    keys = ("right_place_share", "route_longest_hop_m", "route_reaches_goal", "goal_node_m")
    gt = tmap.gt_pose
    if gt is None:
        return dict.fromkeys(keys)
    from scaleframe.navigation.topological_map import route_hops

    xy = np.asarray(gt, np.float64)[:, :2]
    before = frame_poses(records, start_pose)
    right = [r["mode"] != "recover" and r.get("node") is not None and p is not None
             and math.dist(xy[int(r["node"])], p[:2]) <= RIGHT_PLACE_M for r, p in zip(records, before, strict=True)]
    route = [int(n) for n in start_route]
    hops = route_hops(tmap, route)
    return {"right_place_share": round(float(np.mean(right)), 4) if right else None,
            "route_longest_hop_m": round(float(hops.max()), 2) if len(hops) else (0.0 if route else None),
            "route_reaches_goal": bool(route) and goal_node is not None and route[-1] == goal_node,
            "goal_node_m": None if goal_node is None else round(math.dist(xy[goal_node], tuple(goal)[:2]), 3)}


def lost_diagnostics(tmap: TopologicalMap, records: list[dict[str, Any]], start_pose: Any,
                     rate_hz: float) -> dict[str, Any]:
    """Per trial, where the map has ground-truth node poses: when the robot said it was lost, and
    where its lost spells ended (issue: recovery's own figures).

    - ``off_map_frames`` / ``off_map_lost``: the frames taken more than :data:`RIGHT_PLACE_M` from
      every map node, and how many of them were lost (recovering, or driving on from a best node
      the localization doubts); ``on_map_frames`` / ``on_map_lost`` the same for the others;
    - ``lost_spells``: runs of lost frames; ``lost_spells_right_place``: of those that ended before
      the trial did, the ones whose first localized frame's node lies within :data:`RIGHT_PLACE_M`
      of the robot; ``lost_spell_s``: each spell's length in seconds, in order.

    All None without ``gt_pose``.
    """
    keys = ("off_map_frames", "off_map_lost", "on_map_frames", "on_map_lost", "lost_spells",
            "lost_spells_right_place", "lost_spell_s")
    gt = tmap.gt_pose
    if gt is None or not records:
        return dict.fromkeys(keys)
    nodes = np.asarray(gt, np.float64)[:, :2]
    before = frame_poses(records, start_pose)
    where = np.array([p[:2] if p is not None else (np.nan, np.nan) for p in before], np.float64)
    nearest = np.full(len(where), np.inf)
    for i in range(0, len(where), 256):  # frames x nodes in chunks
        nearest[i:i + 256] = np.linalg.norm(where[i:i + 256, None, :] - nodes[None, :, :], axis=-1).min(1)
    known = np.isfinite(where).all(1)
    lost = np.array([bool(r["lost"]) for r in records])  # a recovering frame's localization is lost too
    off = known & (nearest > RIGHT_PLACE_M)
    on = known & ~off
    right, lengths, run = 0, [], 0
    for r, p, is_lost in zip(records, before, lost, strict=True):
        if is_lost:
            run += 1
            continue
        if run:
            lengths.append(round(run / rate_hz, 2))
            node = r.get("node")
            right += int(node is not None and p is not None and math.dist(nodes[int(node)], p[:2]) <= RIGHT_PLACE_M)
            run = 0
    if run:  # lost when the trial ended
        lengths.append(round(run / rate_hz, 2))
    return {"off_map_frames": int(off.sum()), "off_map_lost": int((off & lost).sum()),
            "on_map_frames": int(on.sum()), "on_map_lost": int((on & lost).sum()),
            "lost_spells": len(lengths), "lost_spells_right_place": right, "lost_spell_s": lengths}


def trial_row(task: Task, result: Any, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The results file's row of one trial; ``extra``: the runner's diagnostics (component,
    diagnostic, :func:`map_diagnostics`, an oracle's notes)."""
    spec = task.spec
    poses = [r["pose"] for r in result.records if r["pose"] is not None]
    return {
        **(extra or {}),
        "method": task.method, "trial_id": spec.trial_id, "scenario": spec.scenario,
        "difficulty": spec.difficulty, "condition": spec.condition, "seed": spec.seed,
        "route_length_m": round(spec.route_length_m, 3),
        "success": bool(result.success), "reason": result.reason, "collided_with": result.collided_with,
        "steps": result.steps,
        "distance_m": round(result.distance_m, 3),
        # until the first intervention: a trial ends at its first intervention, so it is the trial's distance
        "distance_until_intervention_m": round(result.distance_m, 3),
        "spl": round(spl(result.success, spec.route_length_m, result.distance_m), 4),
        "time_lost_s": round(result.time_lost_s, 2), "recoveries": result.recoveries,
        "recoveries_succeeded": result.recoveries_succeeded,
        "final_distance_m": None if result.final_distance_m is None else round(result.final_distance_m, 3),
        "path": [[round(p[0], 2), round(p[1], 2)] for p in poses[::5]],
    }


# -- results file ----------------------------------------------------------------------------


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows of a results file; an interrupted last line is dropped (it is rerun)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a line cut by a kill: everything before it is whole
    return rows


def append_row(path: Path, row: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(row, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def write_sorted(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    rows = sorted(rows, key=lambda r: (r["method"], r["trial_id"]))
    tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    tmp.replace(path)


# -- executors ---------------------------------------------------------------------------------

_runner: TrialRunner | None = None


def _init(disabled: tuple[str, ...]) -> None:
    global _runner
    import torch

    torch.set_num_threads(1)
    _runner = TrialRunner(disabled)


def _work(task: Task) -> tuple[dict[str, Any], float]:
    assert _runner is not None
    return _runner.run(task)


def run_local(tasks: list[Task], workers: int) -> Iterator[tuple[dict[str, Any], float]]:
    disabled = tasks[0].disabled if tasks else ()
    if workers <= 1 or len(tasks) <= 1:
        _init(disabled)
        for task in tasks:
            yield _work(task)
        return
    with mp.get_context("spawn").Pool(min(workers, len(tasks)), _init, (disabled,)) as pool:
        yield from pool.imap_unordered(_work, tasks)


def run_ray(tasks: list[Task], workers: int, address: str | None = None
            ) -> Iterator[tuple[dict[str, Any], float]]:
    from scaleframe.errors import ConfigError

    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs Ray: pip install 'scaleframe[ray]'") from None
    if not ray.is_initialized():
        if address:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, workers), ignore_reinit_error=True, log_to_driver=False,
                     include_dashboard=False)

    @ray.remote(num_cpus=1)
    class RayWorker:  # an actor keeps its worlds and navigators between trials, as a local worker does
        def __init__(self, disabled: tuple[str, ...]) -> None:
            _init(disabled)

        def run(self, task: Task) -> tuple[dict[str, Any], float]:
            return _work(task)

    disabled = tasks[0].disabled if tasks else ()
    actors = [RayWorker.remote(disabled) for _ in range(max(1, min(workers, len(tasks))))]
    pending = {actors[i % len(actors)].run.remote(t): t for i, t in enumerate(tasks)}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            pending.pop(ref)
            yield ray.get(ref)


def execute(tasks: Iterable[Task], executor: str, workers: int, address: str | None,
            on_row: Callable[[dict[str, Any], float], None]) -> None:
    tasks = list(tasks)
    stream = run_ray(tasks, workers, address) if executor == "ray" else run_local(tasks, workers)
    for row, seconds in stream:
        on_row(row, seconds)
