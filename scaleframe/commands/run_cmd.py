"""``scaleframe run``: one navigation trial with the deployment loop of Algorithm 2."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scaleframe.commands.options import add_config_options, check_output, config_from_args, count
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager

if TYPE_CHECKING:  # torch, OpenCV and the navigation stack are imported when a run starts, not for --help
    import numpy as np

    from scaleframe.navigation.trial import TrialResult

__all__ = ["register", "run_navigation"]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "run", help="navigate to a goal image in a world (Algorithm 2)",
        description="Navigate to a goal image in a world (Algorithm 2). Without options: the shipped garden "
                    "bundle and map, in the garden, from a sampled start to a sampled goal whose route is "
                    "'easy' (--difficulty easy), with recovery by MPPI over the affordance model.")
    parser.add_argument("--bundle", help="trained bundle folder (default: the shipped garden bundle, "
                                         "scaleframe/assets/garden-bundle)")
    parser.add_argument("--map", dest="map_path", help="topological map file from `scaleframe map` (default: "
                                                       "the shipped garden map, scaleframe/assets/garden-map.h5)")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--start", help="start pose x,y,yaw (simulation)")
    start.add_argument("--start-random", action="store_true", help="a random start on the paths")
    start.add_argument("--start-off-path", action="store_true", help="a random start away from the paths")
    goal = parser.add_mutually_exclusive_group()
    goal.add_argument("--goal", help="goal pose x,y,yaw: its image is rendered there (simulation)")
    goal.add_argument("--goal-image", help="goal image (PNG), at the world's image size")
    goal.add_argument("--difficulty", choices=("easy", "medium", "hard"),
                      help="sample a start and goal whose route length is in this band (the default, with "
                           "easy, when neither --goal nor --goal-image is given)")
    parser.add_argument("--lighting", metavar="PRESET",
                        help="lighting of this trial; the simulated worlds have morning and afternoon (the "
                             "data's) and noon, dusk, overcast (unseen); default: world.lighting, afternoon")
    parser.add_argument("--obstacles", type=count(0), default=0,
                        help="novel obstacles placed on the route (default 0)")
    parser.add_argument("--slip", type=float, help="wheel slip strength of this trial, 0-1 (default: world.slip, 0)")
    parser.add_argument("--no-recovery", action="store_true", help="when lost, take the best node anyway")
    parser.add_argument("--max-steps", type=count(1),
                        help="time limit in control steps (default: navigation.max_steps)")
    parser.add_argument("--seed", type=int, help="seed of the trial: start, goal, conditions (default: the "
                                                 "config's seed, 0)")
    parser.add_argument("--out", help="write the trajectory, decisions and outcome as JSON")
    parser.add_argument("--quiet", action="store_true", help="print only the outcome")
    parser.add_argument("--viz", action="store_true", help="draw the run live in a browser (prints the URL)")
    parser.add_argument("--viz-host", default="127.0.0.1", help="address the visualizer listens on")
    parser.add_argument("--static-html", metavar="FILE.html", help="write the run as a self-contained page")
    add_config_options(parser)
    parser.set_defaults(handler=run_navigation)


def parse_pose(text: str, flag: str) -> tuple[float, float, float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{flag} {text!r}: expected x,y or x,y,yaw in metres and radians, e.g. {flag} 3.5,-2,1.57")
    return values[0], values[1], values[2] if len(values) == 3 else 0.0


def read_goal_image(path: str, size: int | None) -> np.ndarray:
    """The goal image as ``uint8 [size, size, 3]`` RGB; ConfigError (one line) when it is missing,
    not an image or not ``size`` x ``size`` (any size when ``size`` is None)."""
    import cv2

    if not Path(path).is_file():
        raise ConfigError(f"--goal-image {path}: no such file")
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigError(f"--goal-image {path}: not a readable image file")
    if size is not None and bgr.shape[:2] != (size, size):
        raise ConfigError(f"--goal-image {path} is {bgr.shape[1]}x{bgr.shape[0]}, the bundle sees {size}x{size}; "
                          "resize it or render the goal at that size")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def run_navigation(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.components import preflight_world
    from scaleframe.deployment import check_asset_kinds, check_assets_agree, default_assets

    check_output(args.out)
    check_output(args.static_html, "--static-html")
    if args.no_recovery:
        args.set.append("recovery.enabled=false")
    if args.max_steps is not None:
        args.set.append(f"navigation.max_steps={args.max_steps}")
    if args.seed is not None:
        args.set.append(f"seed={args.seed}")
    config = config_from_args(args, pm)
    _refuse_oracle_off_simulation(config)
    bundle_path, map_path = default_assets(args.bundle, args.map_path)
    world_sel = config["world"]
    # everything the arguments and the files' headers can refuse is refused before anything is built
    check_assets_agree(world_sel.name, world_sel.config, bundle_path, map_path)
    check_asset_kinds(bundle_path, map_path)
    start = parse_pose(args.start, "--start") if args.start else None
    goal = parse_pose(args.goal, "--goal") if args.goal else None
    goal_rgb = _goal_image(args.goal_image, bundle_path) if args.goal_image else None
    preflight_world(world_sel.info.component.factory, world_sel.config)  # e.g. no GL library
    if not args.quiet:
        print(_announce(args, config, bundle_path, map_path), flush=True)
    return _navigate(args, pm, config, bundle_path, map_path, start, goal, goal_rgb)


def _navigate(args: argparse.Namespace, pm: ScaleframePluginManager, config: Any, bundle_path: Path,
              map_path: Path, start: tuple[float, float, float] | None, goal: tuple[float, float, float] | None,
              goal_rgb: np.ndarray | None) -> int:
    """Build the world and the navigator, drive the trial, print its outcome (after every check)."""
    import torch

    from scaleframe.deployment import (
        TrialRequest,
        build_navigator,
        check_frame_size,
        method_label,
        reset_options,
        run_document,
    )
    from scaleframe.navigation.console import ConsoleReporter
    from scaleframe.navigation.trial import run_trial

    # one thread, as each of eval's workers runs: the same float sums as its rows, and on networks
    # this small a second thread spends more CPU waiting than it saves (a third of the start-up)
    torch.set_num_threads(1)
    say = None if args.quiet else print

    def progress(line: str) -> None:
        if say is not None:
            say(f"[run] {line}")

    world_sel = config["world"]
    viz = None
    if args.viz or args.static_html:  # registered before the navigator, so it keeps the candidates
        from scaleframe.viz.visualizer import Visualizer

        viz = Visualizer.start(serve=args.viz, host=args.viz_host, static_html=args.static_html)
        pm.register(viz, name="visualizer")
    began = time.process_time()
    world = config.build("world")
    progress(f"world {world_sel.name}: built ({time.process_time() - began:.1f} s of CPU)")
    try:
        navigator, bundle, tmap = build_navigator(config, bundle_path, map_path, pm, say=say, world=world,
                                                  world_name=world_sel.name, progress=progress,
                                                  keep_precomputed=True)
        check_frame_size(world, world_sel.name, bundle)
        request = TrialRequest(start=start, start_off_path=args.start_off_path, goal=goal, goal_rgb=goal_rgb,
                               difficulty=args.difficulty, lighting=args.lighting, slip=args.slip,
                               obstacles=args.obstacles)
        options = reset_options(world, world_sel.name, request, config.core.seed, config)
        rate = float(world.control_rate_hz)
        if not args.quiet:
            pm.register(ConsoleReporter(rate_hz=rate, recovery=navigator.recovery is not None),
                        name="console-reporter")
        result = run_trial(world, navigator, pm.hook, options, config.core.seed, trial_id="run",
                           method=method_label(config, bundle, navigator.recovery is not None),
                           world_name=world_sel.name, goal_rgb=request.goal_rgb)
        if args.out:
            out = Path(args.out)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(run_document(world_sel, world, bundle_path, map_path, options, result),
                                      indent=1))
    finally:
        world.close()
    summary = result.summary()
    recoveries = (f"recoveries {result.recoveries_succeeded}/{result.recoveries}" if navigator.recovery is not None
                  else "no recovery")
    print(f"outcome: {'success' if result.success else 'failure'} ({result.reason}), {summary['steps']} steps "
          f"({summary['steps'] / rate:.1f} s), {result.distance_m:.1f} m driven, {to_go(result)}, lost for "
          f"{result.time_lost_s:.1f} s, {recoveries}")
    if viz is not None:
        viz.close(hold=True)
    return 0 if result.success else 1


def to_go(result: TrialResult) -> str:
    """How far the robot ended from the goal: along the paths (the world's geodesic distance at
    the last step) and in a straight line; unknown in a world without ground truth (a robot)."""
    geodesic = next((r["geodesic_to_goal"] for r in reversed(result.records)
                     if r.get("geodesic_to_goal") is not None), None)
    straight = result.final_distance_m
    if straight is None and geodesic is None:
        return "distance to the goal unknown (the world has no ground truth)"
    if geodesic is None:
        return f"{straight:.1f} m to go in a straight line"
    line = f" ({straight:.1f} m in a straight line)" if straight is not None else ""
    return f"{float(geodesic):.1f} m to go along the paths{line}"


def _goal_image(path: str, bundle_path: Path) -> np.ndarray:
    """``--goal-image`` read and checked against the frame size the bundle's header records (where
    a bundle does not record it, the loaded bundle refuses a goal image of another size)."""
    from scaleframe.deployment import bundle_image_size

    return read_goal_image(path, bundle_image_size(bundle_path))


def _refuse_oracle_off_simulation(config: Any) -> None:
    """A diagnostic method (``oracle-*``) reads the simulator's ground truth: refused, before the
    world is built or anything moves, in a world that is not simulated (the real robot). In a
    simulated world it runs, and the outcome line says it is a diagnostic."""
    from scaleframe.evaluation.oracles import check_world_settings, diagnostic_settings

    diagnostic = diagnostic_settings(config)
    if diagnostic is not None:
        world = config["world"]
        check_world_settings(config["method"].name, diagnostic.diagnostic, world.name, world.config)


def _announce(args: argparse.Namespace, config: Any, bundle_path: Path, map_path: Path) -> str:
    """The first line of a run: which bundle, map, world and goal, and for how long."""
    from scaleframe.deployment import PACKAGED

    shipped = bundle_path.parent == PACKAGED and map_path.parent == PACKAGED
    assets = (f"the shipped bundle and map ({PACKAGED})" if shipped else f"bundle {bundle_path}, map {map_path}")
    if args.goal_image:
        goal = f"the goal image {args.goal_image}"
    elif args.goal:
        goal = f"the goal pose {args.goal}"
    else:
        goal = f"a sampled {args.difficulty or 'easy'} route's goal (seed {config.core.seed})"
    limit = config.core.navigation.max_steps
    from scaleframe.evaluation.oracles import diagnostic_settings

    oracle = (f"; {config['method'].name} is a diagnostic: it reads the simulator's ground truth, it is not a method"
              if diagnostic_settings(config) is not None else "")
    return (f"run: {assets} in {config['world'].name}, to {goal}, at most {limit} steps; progress every 10 "
            f"steps, then the outcome (exit 0 when the goal is reached, 1 otherwise){oracle}")
