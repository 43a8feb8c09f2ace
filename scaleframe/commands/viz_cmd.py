"""``scaleframe viz replay RUN.json``: play a recorded run back in a browser, or export it as a page."""

from __future__ import annotations

import argparse
import time

from scaleframe.commands.options import check_output
from scaleframe.errors import ConfigError
from scaleframe.plugins import ScaleframePluginManager


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("viz", help="visualize recorded runs (meshcat, in a browser)")
    actions = parser.add_subparsers(dest="viz_action", metavar="ACTION", required=True,
                                    parser_class=type(parser))
    replay = actions.add_parser("replay", help="play back a run recorded with `scaleframe run --out`")
    replay.add_argument("run", metavar="RUN.json", help="the run file")
    replay.add_argument("--speed", type=float, default=1.0, help="playback speed, 1 = real time (default)")
    replay.add_argument("--static-html", metavar="FILE.html",
                        help="write a self-contained page (no server needed) instead of serving")
    replay.add_argument("--map", dest="map_path", help="the map the run used, if it has moved")
    replay.add_argument("--seed", type=int, default=0, help="phases of the moving bus and pedestrians")
    replay.add_argument("--no-camera", action="store_true", help="do not render the camera frames")
    replay.add_argument("--viz-host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    replay.add_argument("--viz-port", type=int, default=None, help="port (default: the first free from 7000)")
    replay.set_defaults(handler=replay_run)


def replay_run(args: argparse.Namespace, pm: ScaleframePluginManager) -> int:
    from scaleframe.viz.page import write_static_html
    from scaleframe.viz.replay import load_run, replay_recording
    from scaleframe.viz.server import VizServer

    check_output(args.static_html, "--static-html")
    if not args.speed > 0:
        raise ConfigError(f"--speed {args.speed}: give a positive playback speed, e.g. --speed 2")
    run = load_run(args.run)
    _refuse_a_map_of_another_world(args.run, run, args.map_path)
    recording = replay_recording(run, pm, args.map_path, args.seed, camera=not args.no_camera,
                                 title=f"replay of {args.run}")
    recording.info["speed"] = args.speed
    if args.static_html:
        path = write_static_html(recording, args.static_html, args.speed)
        print(f"wrote {path} ({len(recording.frames)} steps); open it in a browser")
        return 0
    server = VizServer(args.viz_host, args.viz_port, title=f"replay of {args.run}")
    server.publish(recording)
    print(f"visualizer: open {server.url} in a browser (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        server.close()


def _refuse_a_map_of_another_world(path: str, run: dict, map_path: str | None) -> None:
    """A map (``--map``, or the one the run file names) made in another world than the run's is
    refused in one line, before the world is rebuilt."""
    from pathlib import Path

    from scaleframe.world_record import difference, label, map_record, recorded_layout, show

    tmap = map_path or run.get("map")
    if tmap is None or not Path(tmap).is_file():
        return  # the replay says the map is missing
    world = run["world"]
    found = difference(map_record(tmap), recorded_layout({"scenario": world.get("name"), **world}))
    if found is not None:
        key, theirs, mine = found
        raise ConfigError(f"map {tmap} was made with {label(key)} = {show(theirs)}, but run {path} ran in a world "
                          f"with {show(mine)}; pass --map with the map that run used")
