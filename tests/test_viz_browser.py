"""The visualizer in a real browser: headless Chromium draws a short run, live and as a static page.

A short synthetic trial (the real garden world at scale 0.2, a map along one of its routes, the
ground-truth stand-in model of ``scaleframe.viz.demo``) is driven by ``run_trial`` with the
visualizer registered. Chromium screenshots the live page and the exported file; the markers are
unlit and of hues the world does not use, so counting pixels of each colour says what is drawn.
With ``view=follow`` the camera is close behind the robot, so the robot is in the middle of the
picture; the page's own first view frames the robot, its route and the goal beside the overlay.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from scaleframe.viz.scene import Palette

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")]
W, H = 1024, 768
HUD = (0, 0, 340, 500)  # the overlay at the top left (its legend repeats the marker colours)


def screenshot(url: str, out: Path, profile: Path, size: tuple[int, int] = (W, H)) -> np.ndarray:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
           f"--user-data-dir={profile}", f"--screenshot={out}", f"--window-size={size[0]},{size[1]}",
           "--virtual-time-budget=8000", url]
    subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    image = cv2.imread(str(out))
    assert image is not None, f"chromium wrote no screenshot of {url}"
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def colour_mask(image: np.ndarray, colour: int, tol: int = 40) -> np.ndarray:
    rgb = np.array([(colour >> 16) & 255, (colour >> 8) & 255, colour & 255])
    mask = (np.abs(image.astype(np.int32) - rgb).max(-1) <= tol)
    x0, y0, x1, y1 = HUD
    mask[y0:y1, x0:x1] = False
    mask[image.shape[0] - 45:, :] = False  # the control bar
    return mask


def centre_count(mask: np.ndarray, half: int = 90) -> int:
    h, w = mask.shape
    return int(mask[h // 2 - half:h // 2 + half, w // 2 - half:w // 2 + half].sum())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A localized run and a run that starts lost, each with the live server and a static export."""
    from scaleframe.plugins import load_plugins
    from scaleframe.viz.demo import build_demo, run_demo
    from scaleframe.viz.visualizer import Visualizer

    out = tmp_path_factory.mktemp("viz")
    made = {}
    for name, lost in (("navigate", False), ("recover", True)):
        pm = load_plugins()
        viz = Visualizer.start(serve=True, static_html=out / f"{name}.html", announce=False)
        pm.register(viz, name="visualizer")
        demo = build_demo(pm, lost_start=lost, max_steps=12)
        result = run_demo(demo, pm.hook)
        demo.world.close()
        made[name] = (viz, result)
    yield out, made
    for viz, _ in made.values():
        viz.close()


def test_live_page_draws_robot_map_and_route(runs):
    out, made = runs
    viz, result = made["navigate"]
    assert result.steps >= 10 and result.time_lost_s == 0
    shot = screenshot(viz.url + "#frame=last&view=follow", out / "live.png", out / "profile-live")
    robot, nodes, route = (colour_mask(shot, c) for c in (Palette.ROBOT, Palette.MAP_NODE, Palette.ROUTE))
    assert centre_count(robot) > 150, "the robot is not drawn where the camera follows it"
    assert nodes.sum() > 300, "no map nodes drawn"
    assert route.sum() > 300, "no route drawn"
    # the route runs from the robot's node onward: some of it is near the robot
    assert centre_count(route, 200) > 50
    cam = shot[55:145, 20:110]  # the camera frame in the overlay
    assert cam.std() > 10, "the camera frame is not shown"


def test_static_page_renders_the_same_as_the_live_one(runs):
    out, made = runs
    live = screenshot(made["navigate"][0].url + "#frame=last", out / "live2.png", out / "profile-a")
    static = screenshot((out / "navigate.html").resolve().as_uri() + "#frame=last", out / "static.png",
                        out / "profile-b")
    for colour in (Palette.ROBOT, Palette.MAP_NODE, Palette.ROUTE):
        a, b = colour_mask(live, colour).sum(), colour_mask(static, colour).sum()
        assert b > 100 and 0.8 < b / a < 1.25, f"colour {colour:06x}: {a} pixels live, {b} in the file"


def test_recovery_is_drawn_in_its_own_colours(runs):
    out, made = runs
    viz, result = made["recover"]
    assert result.recoveries >= 1
    lost_steps = [f["t"] for f in viz.recording.frames if f["hud"]["variant"] == "recover"]
    shot = screenshot((out / "recover.html").resolve().as_uri()
                      + f"#frame={lost_steps[len(lost_steps) // 2]}&view=follow",
                      out / "recover.png", out / "profile-c")
    assert centre_count(colour_mask(shot, Palette.ROBOT_RECOVER)) > 150, "the recovering robot is not orange"
    assert centre_count(colour_mask(shot, Palette.ROBOT)) < 20
    assert colour_mask(shot, Palette.PLAN).sum() > 100, "the chosen plan's subgoals are not drawn"


@pytest.fixture(scope="module")
def full_scale_run(tmp_path_factory):
    """A few steps in the garden at its full size, where trees stand close to the paths, live and as a file."""
    from scaleframe.plugins import load_plugins
    from scaleframe.viz.demo import build_demo, run_demo
    from scaleframe.viz.visualizer import Visualizer

    out = tmp_path_factory.mktemp("viz-full")
    pm = load_plugins()
    viz = Visualizer.start(serve=True, static_html=out / "garden.html", announce=False)
    pm.register(viz, name="visualizer")
    demo = build_demo(pm, scale=1.0, max_steps=4)
    run_demo(demo, pm.hook)
    demo.world.close()
    yield out, viz
    viz.close()


@pytest.mark.parametrize("page", ["live", "file"])
def test_first_view_shows_the_robot_its_route_and_the_goal_from_above_the_trees(full_scale_run, page):
    # the first frame as a page opens on it, in a small window: the camera must not start among the
    # trees (a view of leaves and trunks) nor put the robot behind the overlay
    out, viz = full_scale_run
    url = viz.url if page == "live" else (out / "garden.html").resolve().as_uri()
    shot = screenshot(url + "#play=0", out / f"first-{page}.png", out / f"profile-first-{page}", (800, 600))
    robot, goal, nodes = (colour_mask(shot, c) for c in (Palette.ROBOT, Palette.GOAL, Palette.MAP_NODE))
    assert robot.sum() > 60, f"the robot is not visible in the first view ({robot.sum()} pixels)"
    assert goal.sum() > 20, f"the goal is not visible in the first view ({goal.sum()} pixels)"
    assert nodes.sum() > 20, f"the route's map nodes are not visible in the first view ({nodes.sum()} pixels)"
