"""What the visualizer costs the control loop, on the synthetic demo trial (``scaleframe.viz.demo``).

Off, it is not registered: the loop's hook calls have no implementation to run. On, each event
hook is timed from inside (drawing the step, packing its commands, encoding the camera frame,
handing it to the server thread), with the live server running and one websocket client
connected, as with a browser open. Also the start-of-trial cost (the world's geometry and the
map) and writing the self-contained page.

The loop with the visualizer off and on runs as alternating trials (off, on, on, off, ... see
``paired.py``), one pair of trials giving one ratio of their times per step; the median ratio is
reported with its interquartile range and the number of pairs.

    python benchmarks/bench_viz.py [--steps 60] [--pairs 5] [--scenario garden] [--scale 0.2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import platform
import statistics
import threading
import time
from pathlib import Path
from typing import Any

from paired import Paired, describe

from scaleframe.hookspecs import hookimpl
from scaleframe.plugins import load_plugins
from scaleframe.viz.demo import build_demo, run_demo
from scaleframe.viz.server import VizServer
from scaleframe.viz.visualizer import Visualizer

OUT = Path(__file__).parent / "results" / "bench_viz.json"


class TimedVisualizer(Visualizer):
    """The visualizer with a stopwatch around each hook."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.times: dict[str, list[float]] = {}

    def _timed(self, name: str, fn: Any, event: Any) -> None:
        t = time.perf_counter()
        fn(event=event)
        self.times.setdefault(name, []).append(time.perf_counter() - t)

    @hookimpl
    def scaleframe_trial_start(self, event: Any) -> None:
        self._timed("trial_start", super().scaleframe_trial_start, event)

    @hookimpl
    def scaleframe_plan_chosen(self, event: Any) -> None:
        self._timed("plan_chosen", super().scaleframe_plan_chosen, event)

    @hookimpl
    def scaleframe_step(self, event: Any) -> None:
        self._timed("step", super().scaleframe_step, event)

    @hookimpl
    def scaleframe_trial_end(self, event: Any) -> None:
        self._timed("trial_end", super().scaleframe_trial_end, event)


def browser_stand_in(url: str, stop: threading.Event, received: list[int]) -> threading.Thread:
    """A websocket client reading every frame, as an open page would."""
    import tornado.websocket

    async def read() -> None:
        ws = await tornado.websocket.websocket_connect(url.replace("http://", "ws://") + "ws?from=0")
        while not stop.is_set():
            msg = await ws.read_message()
            if msg is None:
                break
            received.append(len(msg))

    thread = threading.Thread(target=lambda: asyncio.run(read()), daemon=True)
    thread.start()
    return thread


def ms(values: list[float]) -> dict[str, float]:
    return {"median_ms": 1e3 * statistics.median(values), "p90_ms": 1e3 * sorted(values)[int(0.9 * (len(values) - 1))],
            "mean_ms": 1e3 * statistics.fmean(values), "n": len(values)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--pairs", type=int, default=5, help="pairs of trials, visualizer off and on")
    parser.add_argument("--scenario", default="garden")
    parser.add_argument("--scale", type=float, default=0.2)
    args = parser.parse_args()
    results: dict[str, Any] = {"scenario": args.scenario, "scale": args.scale, "steps": args.steps,
                               "pairs": args.pairs}
    page = OUT.parent / "viz.html"

    for lost in (False, True):
        label = "recovering_start" if lost else "localized_start"
        # off: nothing registered
        pm_off = load_plugins()
        off = build_demo(pm_off, args.scenario, args.scale, lost_start=lost, max_steps=args.steps)
        # on: live server, a client connected, and the page written at the end of each trial
        pm_on = load_plugins()
        viz = TimedVisualizer(VizServer(), static_html=page)
        stop, received = threading.Event(), []
        browser_stand_in(viz.url, stop, received)
        time.sleep(0.5)
        pm_on.register(viz, name="visualizer")
        on = build_demo(pm_on, args.scenario, args.scale, lost_start=lost, max_steps=args.steps)
        trial_ms: dict[str, list[float]] = {"off": [], "on": []}
        runs = {"off": (off, pm_off), "on": (on, pm_on)}
        for demo, pm in runs.values():  # a warm-up trial each, not counted
            run_demo(demo, pm.hook)
        time.sleep(0.2)
        viz.times.clear()
        received.clear()
        for i in range(args.pairs):
            for which in (("off", "on") if i % 2 == 0 else ("on", "off")):
                demo, pm = runs[which]
                result = run_demo(demo, pm.hook)
                trial_ms[which].append(1e3 * result.wall_s / result.steps)
                if which == "on":
                    last = result
        time.sleep(0.5)
        stop.set()
        size = page.stat().st_size
        page.unlink()
        off.world.close()
        on.world.close()
        viz.close()
        timing = Paired(trial_ms["off"], trial_ms["on"])
        results[label] = {
            "loop_step_off_ms": round(statistics.median(trial_ms["off"]), 3),
            "loop_step_on_ms": round(statistics.median(trial_ms["on"]), 3),
            # on / off time per step, per pair of trials
            "loop_on_over_off": timing.ratio_summary(),
            "steps": last.steps, "recovering_steps": round(last.time_lost_s * 5),
            "hook_ms": {name: ms(v) for name, v in viz.times.items()},
            "websocket_messages_per_trial": len(received) / args.pairs,
            "websocket_bytes_per_trial": sum(received) / args.pairs,
            "static_page_bytes": size,
        }
    results["machine"] = platform.machine()
    results["note"] = ("hook_ms.step is the per-step cost inside the loop with the visualizer on; "
                       "off, it is not registered. loop_step_* include the demo world's physics and rendering, "
                       "and with the visualizer on the recovery also rolls out every candidate for drawing.")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2))
    print(json.dumps(results, indent=2))
    for label in ("localized_start", "recovering_start"):
        print(describe(f"{label}: loop time per step, visualizer on / off", results[label]["loop_on_over_off"]))


if __name__ == "__main__":
    main()
