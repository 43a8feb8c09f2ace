"""The visualizer without a browser: geometry read from the model, colours by mode, subgoals, serving."""

from __future__ import annotations

import base64
import json
import re
import urllib.error
import urllib.request

import numpy as np
import pytest
import torch
import umsgpack

from scaleframe.events import LocalizedEvent, LostEvent, PlanChosenEvent, StepEvent, TrialEnd, TrialStart
from scaleframe.navigation.topological_map import TopologicalMap
from scaleframe.viz.page import render_page
from scaleframe.viz.scene import SubgoalLocator
from scaleframe.viz.server import VizServer
from scaleframe.viz.visualizer import Visualizer
from scaleframe.viz.world_geometry import world_geometry


@pytest.fixture(scope="module")
def garden():
    from scaleframe_worlds.mujoco_scout.env import ScoutMiniEnv

    env = ScoutMiniEnv("garden", scale=0.2)
    env.reset(seed=0)
    yield env
    env.close()


def _decode(frame_or_cmds) -> list[dict]:
    cmds = frame_or_cmds["cmds"] if isinstance(frame_or_cmds, dict) else frame_or_cmds
    return [umsgpack.unpackb(base64.b64decode(c)) for c in cmds]


def _visible(cmds: list[dict], path: str) -> list[bool]:
    return [c["value"] for c in cmds
            if c["type"] == "set_property" and c["path"] == path and c["property"] == "visible"]


def line_map(n: int = 5) -> TopologicalMap:
    """``n`` nodes 1 m apart along x; latents are their positions."""
    poses = np.c_[np.arange(n, dtype=np.float32), np.zeros(n), np.zeros(n)].astype(np.float32)
    edges = np.array([(i, i + 1) for i in range(n - 1)], np.int64)
    return TopologicalMap(torch.from_numpy(poses[:, :2].copy()), np.arange(n), np.zeros(n, np.int64), poses, poses,
                          edges, np.ones(len(edges), np.float32))


def test_every_geom_is_drawn_or_skipped_with_a_reason(garden):
    m = garden.model
    geo = world_geometry(m, garden.data)
    assert sorted(geo.drawn + list(geo.skipped)) == list(range(m.ngeom))
    robot = [g for g in range(m.ngeom) if m.body(int(m.geom_bodyid[g])).name.startswith("scout_mini/")]
    assert sorted(g for g, why in geo.skipped.items() if why == "robot") == robot
    # collision-only shapes: alpha 0 in group 3
    hidden = [g for g in range(m.ngeom) if g not in robot and (m.geom_group[g] >= 3 or
                                                                (m.geom_matid[g] < 0 and m.geom_rgba[g, 3] == 0))]
    assert sorted(g for g, why in geo.skipped.items() if why == "invisible") == hidden
    assert len(geo.drawn) == m.ngeom - len(robot) - len(hidden)
    # the pool of novel obstacles: one moving body per mocap body
    assert len(geo.moving) == m.nmocap
    assert all(len(b.meshes) == 1 for b in geo.moving)


def test_static_geometry_lies_inside_the_scenario(garden):
    geo = world_geometry(garden.model, garden.data)
    w, h = garden.layout.size
    x0, y0, x1, y1 = geo.bounds
    assert -w / 2 - 1 <= x0 < x1 <= w / 2 + 1 and -h / 2 - 1 <= y0 < y1 <= h / 2 + 1
    assert geo.num_triangles > 100
    # merged by colour: fewer meshes than geoms
    assert len(geo.static) < len(geo.drawn) - len(geo.moving)


def _start(viz: Visualizer, tmap: TopologicalMap) -> None:
    viz.scaleframe_trial_start(event=TrialStart("t", "scale", "garden", (0.0, 0.0, 0.0), (4.0, 0.0, 0.0), None,
                                                {}, None, tmap, (0, 1, 2, 3, 4)))


def _step(viz: Visualizer, t: int, node: int | None, mode: str, route=()) -> dict:
    viz.scaleframe_step(event=StepEvent("t", t, t / 5, np.zeros((8, 8, 3), np.uint8), np.zeros(3, np.float32),
                                        np.zeros(2, np.float32), (0.5 * t, 0.0, 0.0), node, mode, route))
    return viz.recording.frames[-1]


def test_robot_is_magenta_when_localized_red_when_lost_orange_when_recovering():
    viz = Visualizer()
    _start(viz, line_map())
    viz.scaleframe_localized(event=LocalizedEvent("t", 0, 0, -0.5))
    first = _decode(_step(viz, 0, 0, "navigate", (0, 1, 2)))
    assert _visible(first, "/run/robot/navigate") == [True]
    assert _visible(first, "/run/robot/lost") == [False] and _visible(first, "/run/robot/recover") == [False]
    assert _visible(first, "/run/localized") == [True]

    viz.scaleframe_lost(event=LostEvent("t", 1, 0, -12.0, -10.0))
    lost = _step(viz, 1, None, "navigate", (0, 1, 2))  # no recovery: lost, but carrying on
    assert _visible(_decode(lost), "/run/robot/lost") == [True]
    assert _visible(_decode(lost), "/run/localized") == [False]
    assert lost["hud"]["variant"] == "lost" and lost["hud"]["value"] == -12.0

    recover = _step(viz, 2, None, "recover")
    assert _visible(_decode(recover), "/run/robot/recover") == [True]
    assert _visible(_decode(recover), "/run/robot/lost") == [False]
    assert recover["hud"]["variant"] == "recover"

    same = _decode(_step(viz, 3, None, "recover"))
    assert _visible(same, "/run/robot/recover") == []  # only changes are sent


def test_chosen_plan_is_drawn_at_its_subgoal_nodes_and_removed_once_localized():
    viz = Visualizer()
    _start(viz, line_map())
    subgoals = np.array([[1.0, 0.1], [2.0, 0.0], [3.1, 0.0], [40.0, 40.0]], np.float32)  # the last is novel
    cand = np.repeat(subgoals[None], 3, 0)
    viz.scaleframe_plan_chosen(event=PlanChosenEvent("t", 0, np.zeros((4, 2), np.float32), subgoals, 1.5,
                                                     {"novelty": 1.0, "prior": 0.5}, np.zeros((3, 4, 2)),
                                                     np.array([3.0, 1.0, 2.0], np.float32), cand))
    frame = _step(viz, 0, None, "recover")
    assert frame["hud"]["plan"]["subgoal_nodes"] == [1, 2, 3, None]
    assert frame["hud"]["plan"]["novel"] == 1 and frame["hud"]["plan"]["cost"] == 1.5
    paths = {c["path"] for c in _decode(frame) if c["type"] == "set_object"}
    assert {"/run/plan/subgoals", "/run/plan/novel", "/run/plan/path"} <= paths
    back = _decode(_step(viz, 1, 3, "navigate", (3, 4)))
    assert any(c["type"] == "delete" and c["path"] == "/run/plan" for c in back)


def test_subgoals_localize_to_the_nearest_node_or_are_novel():
    locator = SubgoalLocator(line_map(6).latents)
    assert locator.locate(np.array([[2.2, 0.3], [4.9, -0.2], [0.0, 9.0]])) == [2, 5, None]


def test_trial_end_writes_a_page_that_carries_every_frame(tmp_path):
    out = tmp_path / "run.html"
    viz = Visualizer(static_html=out)
    _start(viz, line_map())
    for t in range(3):
        _step(viz, t, t, "navigate", (t, 4))
    viz.scaleframe_trial_end(event=TrialEnd("t", True, "goal", 3, 1.5))
    text = out.read_text()
    data = json.loads(re.search(r"const EMBEDDED = (.*?);\n", text).group(1))
    assert len(data["frames"]) == 3 and data["info"]["outcome"]["reason"] == "goal"
    assert 'src="http' not in text and "MeshCat.Viewer" in text


def _no_remote_loads(text: str) -> list[str]:
    """URLs a page or script would fetch from elsewhere (XML namespace names are not fetched)."""
    return [u for u in re.findall(r"""https?://[^\s"'`)]+""", text) if not u.startswith("http://www.w3.org/")]


def test_the_server_listens_on_loopback_and_serves_only_local_assets():
    server = VizServer(port=None)
    try:
        assert server.host == "127.0.0.1" and server._sockets[0].getsockname()[0] == "127.0.0.1"
        page = urllib.request.urlopen(server.url, timeout=5).read().decode()
        script = urllib.request.urlopen(server.url + "static/main.min.js", timeout=5).read().decode()
        assert '<script src="static/main.min.js">' in page
        assert _no_remote_loads(page) == [] and _no_remote_loads(script) == []
        request = urllib.request.Request(server.url, headers={"Host": f"attacker.example:{server.port}"})
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(request, timeout=5)
        assert refused.value.code == 403
    finally:
        server.close()


def test_self_contained_page_has_no_remote_loads():
    assert _no_remote_loads(render_page("x")) == []


def test_replay_of_a_recorded_run_plays_its_steps(tmp_path):
    from scaleframe.cli import main
    from scaleframe.plugins import load_plugins
    from scaleframe.viz.demo import build_demo, run_demo

    pm = load_plugins()
    demo = build_demo(pm, max_steps=6)
    result = run_demo(demo, pm.hook)
    demo.tmap.save(tmp_path / "map.h5")
    run = {"world": {"name": "garden", **demo.world.config.model_dump(mode="json")}, "map": str(tmp_path / "map.h5"),
           "options": {"goal": list(demo.options["goal"])}, "goal_pose": list(demo.options["goal"]),
           "outcome": result.summary(), "steps": result.records}
    (tmp_path / "run.json").write_text(json.dumps(run))
    demo.world.close()
    out = tmp_path / "replay.html"
    assert main(["viz", "replay", str(tmp_path / "run.json"), "--static-html", str(out), "--speed", "2"]) == 0
    data = json.loads(re.search(r"const EMBEDDED = (.*?);\n", out.read_text()).group(1))
    assert [f["t"] for f in data["frames"]] == [r["t"] for r in result.records]
    assert data["info"]["speed"] == 2.0 and data["frames"][0]["hud"]["image"].startswith("data:image/jpeg")
    assert main(["viz", "replay", str(tmp_path / "missing.json"), "--static-html", str(out)]) == 2
