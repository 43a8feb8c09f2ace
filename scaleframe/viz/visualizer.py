"""The visualizer: an observer plugin of the deployment loop that draws each trial with meshcat.

Register an instance with the plugin manager (``pm.register(Visualizer(...))``) and every trial that
``run_trial`` drives is drawn: the world's geometry from its MuJoCo model, the moving bus and
pedestrians, the robot (magenta when localized, red when lost, orange while recovering) and its
trail, the topological map at its nodes' recorded ground-truth poses, the current route, the
localized node, and while recovering the chosen plan's imagined subgoals where they localize on
the map, with the best candidates. The camera frame, the localized node's image and the plan's
cost are shown beside the scene.

It only observes: it reads the events and the world's ``data``, never changes them. When it is not
registered it costs the loop nothing; when it is, a step costs what ``benchmarks/bench_viz.py``
measures (a few milliseconds).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.hookspecs import hookimpl
from scaleframe.viz.page import write_static_html
from scaleframe.viz.recording import Recording, b64, image_data_url
from scaleframe.viz.scene import PlanView, RunScene, StepView, SubgoalLocator
from scaleframe.viz.server import VizServer, is_loopback
from scaleframe.viz.world_geometry import WorldGeometry, body_matrix, world_geometry

if TYPE_CHECKING:
    from scaleframe.interfaces import World
    from scaleframe.navigation.topological_map import TopologicalMap

#: the page's playback rate of a trial told without its world (``TrialStart.world_object`` None)
UNKNOWN_WORLD_RATE_HZ = 5.0
#: how many of the lowest-cost candidate plans are drawn (their final subgoal, where it localizes)
DRAWN_CANDIDATES = 12


def scene_for_world(world: Any) -> WorldGeometry | None:
    """The geometry of a MuJoCo-backed world (``model`` and ``data`` attributes), else None."""
    model, data = getattr(world, "model", None), getattr(world, "data", None)
    if model is None or data is None or not hasattr(model, "ngeom"):
        return None
    return world_geometry(model, data)


def map_node_poses(tmap: TopologicalMap | None) -> np.ndarray | None:
    """Where to draw the nodes: their recorded ground-truth poses (odometry if none were recorded)."""
    if tmap is None:
        return None
    poses = tmap.gt_pose if tmap.gt_pose is not None else tmap.odom
    return None if poses is None else np.asarray(poses, np.float64)


def trial_info(title: str, world: World | None, geometry: WorldGeometry | None, nodes: np.ndarray | None,
               goal_rgb: np.ndarray | None) -> dict[str, Any]:
    """The recording's header: title, control rate, the extent to frame, the goal image."""
    if nodes is not None and len(nodes):
        lo, hi = nodes[:, :2].min(0), nodes[:, :2].max(0)
        bounds = [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]
    elif geometry is not None:
        bounds = list(geometry.bounds)
    else:
        bounds = [-10.0, -10.0, 10.0, 10.0]
    rate = world.control_rate_hz if world is not None else UNKNOWN_WORLD_RATE_HZ
    return {"title": title, "rate_hz": float(rate), "bounds": bounds,
            "goal_image": image_data_url(goal_rgb), "live": True}


class Visualizer:
    """Draws trials in a browser (``serve``) and/or writes each as a self-contained page (``static_html``)."""

    def __init__(self, server: VizServer | None = None, static_html: str | Path | None = None,
                 candidates: int = DRAWN_CANDIDATES) -> None:
        self.server, self.static_html = server, None if static_html is None else Path(static_html)
        self.candidates = candidates
        self.recording: Recording | None = None
        self.scene: RunScene | None = None
        self._world: Any = None
        self._tmap: TopologicalMap | None = None
        self._geometry: WorldGeometry | None = None
        self._locator: SubgoalLocator | None = None
        self._plan: PlanView | None = None
        self._value: float | None = None
        self._images_sent: set[int] = set()

    @classmethod
    def start(cls, serve: bool = True, host: str = "127.0.0.1", port: int | None = None,
              static_html: str | Path | None = None, announce: bool = True) -> Visualizer:
        """Start the local server (when ``serve``) and print its URL."""
        server = None
        if serve:
            server = VizServer(host, port)
            if announce:
                print(f"visualizer: open {server.url} in a browser", flush=True)
                if not is_loopback(host):
                    print(f"visualizer: warning: listening on {host}, reachable from other machines",
                          file=sys.stderr, flush=True)
        return cls(server, static_html)

    @property
    def url(self) -> str | None:
        return None if self.server is None else self.server.url

    # -- hooks ------------------------------------------------------------------------------------------

    @hookimpl
    def scaleframe_trial_start(self, event: TrialStart) -> None:
        self._world, self._tmap = event.world_object, event.map_object
        self._geometry = scene_for_world(self._world)
        nodes = map_node_poses(self._tmap)
        tmap = self._tmap
        edges = None if tmap is None else tmap.edges
        latents = None if tmap is None else tmap.latents
        self._locator = SubgoalLocator(latents) if latents is not None and len(latents) else None
        self.scene = RunScene(self._geometry, nodes, edges, event.goal_pose, event.start_pose,
                              None if tmap is None else tmap.weights)
        title = f"{event.method} in {event.world} — trial {event.trial_id}"
        info = trial_info(title, self._world, self._geometry, nodes, event.goal_rgb)
        self.recording = Recording(info, b64(self.scene.static_commands()), b64(self.scene.reset_commands()))
        self._plan, self._value, self._images_sent = None, None, set()
        if self.server is not None:
            self.server.publish(self.recording)

    @hookimpl
    def scaleframe_localized(self, event: LocalizedEvent) -> None:
        self._value = event.value

    @hookimpl
    def scaleframe_lost(self, event: LostEvent) -> None:
        self._value = event.best_value

    @hookimpl
    def scaleframe_plan_chosen(self, event: PlanChosenEvent) -> None:
        locate = self._locator.locate if self._locator is not None else (lambda z: [None] * len(z))
        cand: list[int] = []
        n = len(event.candidate_costs)
        if event.candidate_subgoals is not None and n:
            best = np.argsort(np.asarray(event.candidate_costs))[: self.candidates]
            # each candidate's last imagined subgoal z_K: where that plan would take the robot
            cand = sorted({c for c in locate(np.asarray(event.candidate_subgoals)[best, -1]) if c is not None})
        self._plan = PlanView(float(event.cost), {k: float(v) for k, v in event.cost_terms.items()},
                              locate(np.asarray(event.subgoals)), cand, n)

    @hookimpl
    def scaleframe_step(self, event: StepEvent) -> None:
        if self.scene is None or self.recording is None:
            return
        view = StepView(event.t, event.time_s, event.pose, event.mode, event.node, event.node is None,
                        tuple(event.route), (float(event.action[0]), float(event.action[1])),
                        event.info.get("value", self._value), event.info.get("geodesic_to_goal"),
                        self._plan if event.mode == "recover" else None, event.rgb)
        self._plan = None
        moving = None
        data = getattr(self._world, "data", None)
        if self._geometry is not None and self._geometry.moving and data is not None:
            moving = {b.body_id: body_matrix(data, b.body_id) for b in self._geometry.moving}
        frame = self.recording.add(view, self.scene.frame_commands(view, moving), self._new_images(view.node))
        if self.server is not None:
            self.server.push(frame)

    @hookimpl
    def scaleframe_trial_end(self, event: TrialEnd) -> None:
        if self.recording is None:
            return
        outcome = {"success": event.success, "reason": event.reason, "steps": event.steps,
                   "distance_m": event.distance_m}
        self.recording.info["outcome"] = outcome
        if self.server is not None:
            self.server.end(outcome)
        if self.static_html is not None:
            write_static_html(self.recording, self.static_html)
            print(f"visualizer: wrote {self.static_html}", flush=True)

    # -- helpers ----------------------------------------------------------------------------------------

    def _new_images(self, node: int | None) -> dict[int, str]:
        """The localized node's image, the first time it is shown (the page keeps it)."""
        rgb = None if self._tmap is None else self._tmap.rgb
        if node is None or rgb is None or node in self._images_sent or not 0 <= node < len(rgb):
            return {}
        self._images_sent.add(node)
        url = image_data_url(np.asarray(rgb[node]))
        return {node: url} if url else {}

    def close(self, hold: bool = False) -> None:
        """Stop serving; with ``hold`` on an interactive terminal, first wait for Enter (or Ctrl-C)."""
        if self.server is None:
            return
        if hold and sys.stdin is not None and sys.stdin.isatty():
            print(f"visualizer: still serving {self.server.url}; press Enter to stop", flush=True)
            try:
                sys.stdin.readline()
            except KeyboardInterrupt:
                pass
        self.server.close()
        self.server = None
