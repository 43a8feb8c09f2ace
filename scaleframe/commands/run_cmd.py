"""``scaleframe run``: one navigation trial with the deployment loop of Algorithm 2."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from scaleframe.commands.options import add_config_options, check_output, config_from_args, count
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("run", help="navigate to a goal image in a world (Algorithm 2)")
    parser.add_argument("--bundle", help="trained bundle folder")
    parser.add_argument("--map", dest="map_path", help="topological map file (scaleframe map)")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--start", help="start pose x,y,yaw (simulation)")
    start.add_argument("--start-random", action="store_true", help="a random start on the paths")
    start.add_argument("--start-off-path", action="store_true", help="a random start away from the paths")
    goal = parser.add_mutually_exclusive_group()
    goal.add_argument("--goal", help="goal pose x,y,yaw: its image is rendered there (simulation)")
    goal.add_argument("--goal-image", help="goal image (PNG), at the world's image size")
    goal.add_argument("--difficulty", choices=("easy", "medium", "hard"),
                      help="sample a start and goal whose route length is in this band")
    parser.add_argument("--lighting", help="lighting preset of this trial")
    parser.add_argument("--obstacles", type=count(0), default=0, help="novel obstacles placed on the route")
    parser.add_argument("--slip", type=float, help="wheel slip strength of this trial")
    parser.add_argument("--no-recovery", action="store_true", help="when lost, take the best node anyway")
    parser.add_argument("--max-steps", type=count(1), help="time limit in control steps")
    parser.add_argument("--seed", type=int, help="seed of the trial (start, goal, conditions)")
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


def read_goal_image(path: str, size: int) -> np.ndarray:
    if not Path(path).is_file():
        raise ConfigError(f"--goal-image {path}: no such file")
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigError(f"--goal-image {path}: not a readable image file")
    if bgr.shape[:2] != (size, size):
        raise ConfigError(f"--goal-image {path} is {bgr.shape[1]}x{bgr.shape[0]}, the bundle sees {size}x{size}; "
                          "resize it or render the goal at that size")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def run_navigation(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.deployment import build_navigator, default_assets
    from scaleframe.navigation.console import ConsoleReporter
    from scaleframe.navigation.navigator import run_trial

    check_output(args.out)
    check_output(args.static_html, "--static-html")
    if args.no_recovery:
        args.set.append("recovery.enabled=false")
    if args.max_steps is not None:
        args.set.append(f"navigation.max_steps={args.max_steps}")
    if args.seed is not None:
        args.set.append(f"seed={args.seed}")
    config = config_from_args(args, pm)
    viz = None
    if args.viz or args.static_html:  # registered before the navigator, so it keeps the candidates
        from scaleframe.viz.visualizer import Visualizer

        viz = Visualizer.start(serve=args.viz, host=args.viz_host, static_html=args.static_html)
        pm.register(viz, name="visualizer")
    bundle_path, map_path = default_assets(args.bundle, args.map_path)
    world_sel = config["world"]
    world = config.build("world")
    try:
        navigator, bundle, tmap = build_navigator(config, bundle_path, map_path, pm)
        size = int(world.observation_space["rgb"].shape[0])
        if size != bundle.image_size:
            raise ConfigError(f"world {world_sel.name!r} renders {size}x{size} but the bundle was trained on "
                              f"{bundle.image_size}x{bundle.image_size}; set world.image_size={bundle.image_size}")
        options: dict[str, Any] = {}
        if args.lighting:
            options["lighting"] = args.lighting
        if args.slip is not None:
            options["slip"] = args.slip
        if args.start:
            options["start"] = parse_pose(args.start, "--start")
        elif args.start_off_path:
            options["start_off_path"] = True
        goal_rgb = None
        if not args.goal_image and not hasattr(world, "render_at"):
            raise ConfigError(f"world {world_sel.name!r} cannot render a goal pose; give the goal as "
                              "--goal-image PNG")
        if args.goal:
            options["goal"] = parse_pose(args.goal, "--goal")
        elif args.goal_image:
            goal_rgb = read_goal_image(args.goal_image, bundle.image_size)
        elif "start" in options:
            raise ConfigError("--start needs a goal: give --goal x,y,yaw or --goal-image")
        else:
            options["difficulty"] = args.difficulty or "easy"
            if options.pop("start_off_path", False):
                # a sampled route's goal, and a start off the paths beside the route's start
                # ("active initialization", as in the evaluation)
                from scaleframe.evaluation.trials import pose_beside

                world.reset(seed=config.core.seed, options={"difficulty": options.pop("difficulty")})
                options["goal"] = tuple(world.route.goal)
                lo, hi = config.core.eval.active_init_offset_m
                options["start"] = pose_beside(world, tuple(world.route.start), lo, hi,
                                               np.random.default_rng([config.core.seed, 1]))
        if args.obstacles:
            options["obstacles"] = args.obstacles
        if not args.quiet:
            pm.register(ConsoleReporter(), name="console-reporter")
        method = config["method"].name if "method" in config else "scale"
        result = run_trial(world, navigator, pm.hook, options, config.core.seed, trial_id="run",
                           method=method + ("" if navigator.recovery else " (no recovery)"),
                           world_name=world_sel.name, goal_rgb=goal_rgb)
    finally:
        world.close()
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({
            "world": {"name": world_sel.name, **world_sel.config.model_dump(mode="json")},
            "bundle": str(bundle_path), "map": str(map_path), "options": _jsonable(options),
            "goal_pose": _jsonable(getattr(world, "goal", None)), "outcome": result.summary(),
            "steps": result.records}, indent=1))
    summary = result.summary()
    print(f"outcome: {'success' if result.success else 'failure'} ({result.reason}), {summary['steps']} steps, "
          f"{result.distance_m:.1f} m, lost {result.time_lost_s:.1f} s, recoveries "
          f"{result.recoveries_succeeded}/{result.recoveries}")
    if viz is not None:
        viz.close(hold=True)
    return 0 if result.success else 1


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
