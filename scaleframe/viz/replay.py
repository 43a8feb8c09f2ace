"""Replaying a recorded run (``scaleframe run --out run.json``) into a recording the page plays.

The run file records, per step, the ground-truth pose, mode, localized node, route and the chosen
plan's subgoal nodes. The world is rebuilt from the file's world settings and reset to the run's
conditions, so the scene, the obstacles and the camera frames (rendered at each recorded pose)
are those of the run. What the file does not hold is drawn approximately or not at all: the
moving bus and pedestrians follow their loops from the phases of ``seed`` (the run's own seed
is not recorded), and the candidates weighed by the planner are not drawn.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from scaleframe.errors import ConfigError
from scaleframe.interfaces import SimulatedWorld
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.viz.recording import Recording, b64, image_data_url
from scaleframe.viz.scene import PlanView, RunScene, StepView
from scaleframe.viz.visualizer import map_node_poses, scene_for_world, trial_info
from scaleframe.viz.world_geometry import body_matrix


def load_run(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        run = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"run file {path} does not exist; record one with `scaleframe run --out {path}`") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path} is not a run file (not JSON: {exc}); record one with `scaleframe run --out`") \
            from None
    missing = [k for k in ("world", "steps") if k not in run]
    if missing or not isinstance(run.get("world"), dict) or "name" not in run["world"]:
        raise ConfigError(f"{path} is not a run file of `scaleframe run --out` (no '{(missing or ['world'])[0]}')")
    return run


def build_world(run: dict[str, Any], pm: Any) -> Any:
    settings = dict(run["world"])
    name = settings.pop("name")
    info = pm.get("world", name)
    try:
        config = info.component.config(**settings)
    except Exception as exc:  # a settings model from another version
        raise ConfigError(f"the run's world settings do not fit world {name!r} here: {exc}") from None
    return info.build(config)


def _reset_options(run: dict[str, Any]) -> dict[str, Any]:
    """The run's conditions, with its recorded start and goal instead of what sampled them."""
    opts = {k: v for k, v in (run.get("options") or {}).items()
            if k not in ("difficulty", "start_off_path", "start", "goal")}
    steps = run["steps"]
    first = next((s["pose"] for s in steps if s.get("pose") is not None), None)
    if first is not None:
        opts["start"] = first
    if run.get("goal_pose") is not None:
        opts["goal"] = run["goal_pose"]
    return opts


def replay_recording(run: dict[str, Any], pm: Any, map_path: str | Path | None = None, seed: int = 0,
                     camera: bool = True, title: str | None = None) -> Recording:
    """Rebuild the world and map of ``run`` and turn its steps into frames."""
    tmap = None
    path = map_path or run.get("map")
    if path is not None:
        if not Path(path).is_file():
            raise ConfigError(f"the run's map {path} is not here; pass the map it used with --map")
        tmap = TopologicalMap.load(path)
    world = build_world(run, pm)
    try:
        _, info = world.reset(seed=seed, options=_reset_options(run))
        geometry = scene_for_world(world)
        nodes = map_node_poses(tmap)
        start = info.get("pose")
        scene = RunScene(geometry, nodes, None if tmap is None else tmap.edges, run.get("goal_pose"),
                         None if start is None else tuple(float(v) for v in start),
                         None if tmap is None else tmap.weights)
        rate = float(world.control_rate_hz)
        header = trial_info(title or f"replay: {run['world']['name']}", world, geometry, nodes, None)
        goal = run.get("goal_pose")
        if camera and goal is not None and isinstance(world, SimulatedWorld):
            header["goal_image"] = image_data_url(world.render_at(goal))
        header["live"] = False
        rec = Recording(header, b64(scene.static_commands()), b64(scene.reset_commands()))
        # the world offers no public way to set its moving bodies to a time; use its own mover if present
        move = getattr(world, "_move_mocaps", None)
        model, data = getattr(world, "model", None), getattr(world, "data", None)
        sent: set[int] = set()
        prev = start
        for s in run["steps"]:
            t = int(s["t"])
            moving = None
            if geometry is not None and geometry.moving and data is not None:
                if move is not None:
                    move((t + 1) / rate)
                    mujoco.mj_kinematics(model, data)
                moving = {b.body_id: body_matrix(data, b.body_id) for b in geometry.moving}
            plan = s.get("plan")
            view = StepView(
                t, t / rate, None if s.get("pose") is None else tuple(float(v) for v in s["pose"]),
                s.get("mode", "navigate"), None if s.get("lost") else s.get("node"), bool(s.get("lost")),
                tuple(s.get("route") or ()), tuple(s.get("action") or (0.0, 0.0)), s.get("value"),
                s.get("geodesic_to_goal"),
                None if not plan else PlanView(float(plan.get("cost", float("nan"))), plan.get("terms") or {},
                                               list(plan.get("subgoal_nodes") or [])),
                # the frame the action was computed from: taken at the pose before the step
                world.render_at(prev) if camera and prev is not None and isinstance(world, SimulatedWorld) else None)
            images = {}
            node = view.node
            if tmap is not None and tmap.rgb is not None and node is not None and node not in sent:
                url = image_data_url(np.asarray(tmap.rgb[node]))
                if url:
                    images[node] = url
                sent.add(node)
            rec.add(view, scene.frame_commands(view, moving), images)
            prev = s.get("pose") or prev
        outcome = run.get("outcome") or {}
        rec.info["outcome"] = {"success": bool(outcome.get("success")), "reason": outcome.get("reason", "?"),
                               "steps": outcome.get("steps", len(run["steps"])),
                               "distance_m": outcome.get("distance_m", 0.0)}
        return rec
    finally:
        world.close()
