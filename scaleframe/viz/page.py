"""The visualizer's web page: meshcat's viewer, a heads-up display and play / pause / speed controls.

One page serves three uses. Served live, it fetches the recording so far from ``snapshot`` and then
follows new frames over a websocket. Served for a replay, or written as a self-contained file
(``--static-html``), it carries the whole recording inline and plays it back by itself.

Only meshcat's own viewer script is loaded (from the installed package: inline in a file, from
the local server otherwise); nothing comes from the network. URL fragment options:
``#frame=N`` or ``#frame=last`` (show that step, paused), ``speed=S``, ``play=0|1``,
``view=follow|overview``.

The page opens on a view from above the trees, steep and from the south, framed so that the robot,
its route and the goal fill the part of the window the overlay leaves free; the camera then moves
with the robot. ``view=follow`` starts close behind and above the robot instead, ``view=overview``
on the whole map. Seen from afar, the robot and the goal marker grow to stay visible.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import meshcat

from scaleframe.viz.recording import Recording
from scaleframe.viz.scene import GOAL_KNOB_M, SCOUT_SIZE, Palette

VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"

_LEGEND = [("robot", Palette.ROBOT), ("lost", Palette.ROBOT_LOST), ("recovering", Palette.ROBOT_RECOVER),
           ("map node", Palette.MAP_NODE), ("route", Palette.ROUTE), ("localized node", Palette.LOCALIZED),
           ("plan subgoal", Palette.PLAN), ("novel subgoal", Palette.NOVEL), ("candidates", Palette.CANDIDATE),
           ("goal", Palette.GOAL)]

_STYLE = """
body{margin:0;font:13px/1.35 system-ui,sans-serif;overflow:hidden;background:#ddd}
#meshcat-pane{width:100vw;height:100vh;overflow:hidden}
#hud{position:absolute;left:8px;top:8px;background:rgba(18,20,28,.85);color:#eee;padding:8px 10px;
  border-radius:6px;width:300px;max-height:calc(100vh - 70px);overflow:auto}
#hud .imgs{display:flex;gap:6px}
#hud figure{margin:0;text-align:center;font-size:11px;color:#bbb}
#hud img{width:92px;height:92px;image-rendering:pixelated;background:#000;border:1px solid #555;display:block}
#status{font-weight:600;padding:2px 8px;border-radius:4px;display:inline-block;margin:6px 0 4px}
.navigate{background:#a000a0}.lost{background:#d00000}.recover{background:#e06000}.arrived{background:#007a20}
.ended{background:#333}
#facts td{padding:0 6px 0 0;vertical-align:top}
#facts td:first-child{color:#aaa}
#legend{margin-top:6px;display:flex;flex-wrap:wrap;gap:2px 10px;font-size:11px}
#legend i{display:inline-block;width:10px;height:10px;margin-right:4px;border:1px solid #444}
#bar{position:absolute;left:0;right:0;bottom:0;background:rgba(18,20,28,.88);color:#eee;padding:6px 10px;
  display:flex;gap:10px;align-items:center}
#bar input[type=range]{flex:1}
#bar button{min-width:64px}
"""

_SCRIPT = r"""
const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
const THREE = MeshCat.THREE;
const $ = (id) => document.getElementById(id);
const opts = Object.fromEntries(new URLSearchParams(location.hash.slice(1)));
const S = {info: {}, reset: [], frames: [], images: {}, shown: -1, playing: false, speed: 1,
           follow: opts.view !== "overview", live: false, followLive: false, ended: false, acc: 0, last: null,
           framed: 0, touched: false, anchor: null};

function bytes(b64) {
  const bin = atob(b64);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}
function run(cmds) { for (const c of cmds) viewer.handle_command_bytearray(bytes(c)); }

// meshcat turns the z-up scene into three.js's y-up world. The camera is placed in that world
// (its parent "rotated" undoes the turn, so that OrbitControls' up and lookAt mean what they say;
// left at identity, the camera looked at a point as high above the ground as the robot is north of
// y = 0, in the tree tops at full scale). look() takes the scene's z-up coordinates, in metres.
const cam = viewer.camera;
viewer.set_transform(["Cameras", "default", "rotated"], new THREE.Matrix4().makeRotationX(Math.PI / 2).toArray());
cam.up.set(0, 1, 0); cam.fov = 45; cam.near = 0.1; cam.far = 5000; cam.updateProjectionMatrix();
viewer.controls.dispose();
viewer.set_camera(cam);
viewer.controls.addEventListener("start", () => { S.touched = true; });
const toThree = (x, y, z) => new THREE.Vector3(x, z, -y);
const fromThree = (v) => [v.x, -v.z, v.y];
// The first view looks down from the south, steeply and from high enough to see over the trees,
// from as far as frames the robot, its route and the goal in the part of the page that the
// overlay leaves free.
const VIEW_ELEVATION = 65 * Math.PI / 180;
const MIN_VIEW_DISTANCE = 22;  // m: 20 m up at least, over the tallest trees (8 m)
const FOLLOW_OFFSET = [0, -9.3, 20];  // "follow robot": close behind and above it, over the trees
const FIRST_VIEW = [["run", "robot"], ["run", "route"], ["markers", "goal"]];
const FRAME_FIRST = opts.view !== "follow" && opts.view !== "overview";
// Seen from afar the robot and the goal would be a pixel or two: they grow to keep this size on screen
const MARKER_PX = 16;
const MARKERS = [{at: ["run", "robot"], size: ROBOT_DRAWN_M,
                  parts: [["run", "robot", "navigate", "body"], ["run", "robot", "lost", "body"],
                          ["run", "robot", "recover", "body"], ["run", "robot", "heading"]]},
                 // the goal grows only across, its pole keeps its height: from above, a wider area and knob
                 {at: ["markers", "goal"], size: 2 * GOAL_KNOB_M, flat: true, parts: [["markers", "goal"]]}];
function look(x, y, offset) {
  // the orbit target at (x, y) on the ground; the camera at ``offset`` from it, or where it was relative to it
  const c = viewer.controls;
  const o = offset ? toThree(...offset) : cam.position.clone().sub(c.target);
  c.target.copy(toThree(x, y, 0));
  cam.position.copy(c.target).add(o);
  c.update();
}
look(0, 0, FOLLOW_OFFSET);

function shown(obj) { for (let o = obj; o; o = o.parent) if (!o.visible) return false; return true; }
function sceneBox(paths) {
  // the visible geometry under each path, in world coordinates
  viewer.scene.updateMatrixWorld(true);
  const box = new THREE.Box3();
  for (const p of paths) {
    const obj = viewer.scene_tree.find(p).object;
    if (!shown(obj)) continue;
    obj.traverseVisible((o) => {
      if (!o.geometry) return;
      if (!o.geometry.boundingBox) o.geometry.computeBoundingBox();
      box.union(o.geometry.boundingBox.clone().applyMatrix4(o.matrixWorld));
    });
  }
  return box;
}
function freeArea() {
  // the page beside the overlay and above the control bar, in normalized device coordinates
  const W = window.innerWidth, H = window.innerHeight;
  const hud = $("hud").getBoundingClientRect(), bar = $("bar").getBoundingClientRect();
  let left = hud.right + 10;
  if (W - left < 0.45 * W) left = 10;  // a narrow window: frame behind the overlay rather than nowhere
  const bottom = Math.min(H, bar.top) - 10, top = 10, right = W - 10;
  return [2 * left / W - 1, 2 * right / W - 1, 1 - 2 * bottom / H, 1 - 2 * top / H];
}
function frameBox(box) {
  // place the camera (elevation VIEW_ELEVATION, from the south) so that the box fills the free area
  if (box.isEmpty()) return false;
  const corners = [];  // three.js world coordinates, for project()
  for (const x of [box.min.x, box.max.x]) for (const y of [box.min.y, box.max.y])
    for (const z of [box.min.z, box.max.z]) corners.push(new THREE.Vector3(x, y, z));
  const xs = corners.map((c) => fromThree(c)[0]), ys = corners.map((c) => fromThree(c)[1]);
  const [ax0, ax1, ay0, ay1] = freeArea();
  cam.aspect = window.innerWidth / window.innerHeight;  // meshcat updates it on resize only
  cam.updateProjectionMatrix();
  const dir = [0, -Math.cos(VIEW_ELEVATION), Math.sin(VIEW_ELEVATION)];
  const [xlo, xhi, ylo, yhi] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  let tx = (xlo + xhi) / 2, ty = (ylo + yhi) / 2;
  const tanHalf = Math.tan(cam.fov * Math.PI / 360);
  let dist = Math.max(MIN_VIEW_DISTANCE, Math.hypot(xhi - xlo, yhi - ylo));
  for (let i = 0; i < 12; i++) {  // perspective is not linear: a few rounds of measure and correct
    look(tx, ty, dir.map((d) => d * dist));
    cam.updateMatrixWorld(true);
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (const c of corners) {
      const q = c.clone().project(cam);
      x0 = Math.min(x0, q.x); x1 = Math.max(x1, q.x); y0 = Math.min(y0, q.y); y1 = Math.max(y1, q.y);
    }
    // move the camera so the box's centre goes to the free area's centre, then nearer or farther
    tx -= ((ax0 + ax1) / 2 - (x0 + x1) / 2) * dist * tanHalf * cam.aspect;
    ty -= ((ay0 + ay1) / 2 - (y0 + y1) / 2) * dist * tanHalf / Math.sin(VIEW_ELEVATION);
    const need = 1.08 * Math.max((x1 - x0) / (ax1 - ax0), (y1 - y0) / (ay1 - ay0));
    dist = Math.max(MIN_VIEW_DISTANCE, dist * need);
  }
  look(tx, ty, dir.map((d) => d * dist));
  viewer.set_dirty();
  return true;
}
function firstView() {
  // the robot, its route and the goal; nothing (false) until the robot is placed
  const box = sceneBox(FIRST_VIEW);
  return !box.isEmpty() && shown(viewer.scene_tree.find(["run", "robot"]).object) ? frameBox(box) : false;
}
function overview() {
  const b = S.info.bounds || [-10, -10, 10, 10];
  S.follow = false; $("follow").checked = false;
  frameBox(new THREE.Box3(new THREE.Vector3(b[0], b[1], 0), new THREE.Vector3(b[2], b[3], 0)));
}
function sizeMarkers() {
  const H = viewer.renderer.domElement.clientHeight || window.innerHeight;
  const tanHalf = Math.tan(cam.fov * Math.PI / 360);
  const at = new THREE.Vector3();
  for (const m of MARKERS) {
    viewer.scene_tree.find(m.at).object.getWorldPosition(at);
    const s = Math.max(1, MARKER_PX * 2 * tanHalf * cam.position.distanceTo(at) / (H * m.size));
    for (const p of m.parts) {
      const obj = viewer.scene_tree.find(p).object;
      if (Math.abs(obj.scale.x - s) > 0.02 * s) {
        viewer.set_property(p, "scale", [s, s, m.flat ? 1 : s]);
        viewer.set_dirty();
      }
    }
  }
}

function fmt(v, digits = 2) { return (v === null || v === undefined) ? "–" : Number(v).toFixed(digits); }
function showHud(h) {
  const status = $("status");
  const label = {navigate: "localized · navigating", lost: "LOST · no recovery",
                 recover: "LOST · recovering"}[h.variant];
  status.textContent = h.mode === "arrived" ? "arrived" : label;
  status.className = h.mode === "arrived" ? "arrived" : h.variant;
  $("cam").src = h.image || "";
  const img = h.node !== null && h.node !== undefined ? S.images[h.node] : undefined;
  $("nodeimg").src = img || "";
  $("nodeimg").style.visibility = img ? "visible" : "hidden";
  $("nodecap").textContent = h.node === null ? "node: none (lost)" : "node " + h.node;
  const rows = [["step", h.t + "  (" + fmt(h.time_s, 1) + " s)"], ["mode", h.mode],
                ["V(z_t, node)", fmt(h.value, 1)], ["v, w", fmt(h.action[0]) + " m/s, " + fmt(h.action[1]) + " rad/s"],
                ["route", h.route_len + " nodes"], ["to goal", h.geodesic === null ? "–" : fmt(h.geodesic, 1) + " m"]];
  if (h.plan) {
    rows.push(["plan cost", fmt(h.plan.cost, 3)]);
    for (const [k, v] of Object.entries(h.plan.terms)) if (v) rows.push(["  " + k, fmt(v, 3)]);
    rows.push(["subgoals", h.plan.subgoal_nodes.map(n => n === null ? "novel" : n).join(", ")]);
    if (h.plan.candidates) rows.push(["candidates", h.plan.candidates + " weighed"]);
  }
  const last = S.shown === S.frames.length - 1;
  if (last && S.info.outcome) {
    const o = S.info.outcome;
    rows.push(["outcome", (o.success ? "goal reached" : o.reason) + ", " + o.steps + " steps, "
                          + fmt(o.distance_m, 1) + " m"]);
  }
  $("facts").innerHTML = rows.map(r => "<tr><td>" + r[0] + "</td><td>" + r[1] + "</td></tr>").join("");
}

function show(k) {
  if (!S.frames.length) return;
  k = Math.max(0, Math.min(k, S.frames.length - 1));
  if (k < S.shown) { run(S.reset); S.shown = -1; }  // frames carry changes only: replay from the reset
  for (let i = S.shown + 1; i <= k; i++) run(S.frames[i].cmds);
  S.shown = k;
  const h = S.frames[k].hud;
  showHud(h);
  // the first frame shown sets the first view (again, if the one at load had no route yet)
  if (S.framed < 2 && !S.touched && FRAME_FIRST) { firstView(); S.framed = 2; }
  if (S.follow && h.pose) {  // the camera moves with the robot, keeping where it shows it
    const [tx, ty] = fromThree(viewer.controls.target), a = S.anchor || h.pose;
    look(tx + h.pose[0] - a[0], ty + h.pose[1] - a[1]);
    S.anchor = [h.pose[0], h.pose[1]];
  }
  $("scrub").max = S.frames.length - 1; $("scrub").value = k;
  $("tlabel").textContent = "step " + h.t + " / " + S.frames[S.frames.length - 1].t;
  viewer.set_dirty();
}
function addFrames(frames) {
  for (const f of frames) {
    if (S.frames.length && f.t <= S.frames[S.frames.length - 1].t) continue;  // already have it
    Object.assign(S.images, f.images); S.frames.push(f);
  }
  $("scrub").max = Math.max(0, S.frames.length - 1);
  if (S.followLive) show(S.frames.length - 1);
}
function setPlaying(p) {
  S.playing = p; S.acc = 0;
  $("play").textContent = p ? "Pause" : "Play";
  if (!p) S.followLive = false;
}
function tick(now) {
  requestAnimationFrame(tick);
  sizeMarkers();
  const dt = S.last === null ? 0 : (now - S.last) / 1000;
  S.last = now;
  if (!S.playing || S.followLive) return;
  S.acc += dt * S.speed * (S.info.rate_hz || 5);
  const n = Math.floor(S.acc);
  if (n <= 0) return;
  S.acc -= n;
  if (S.shown >= S.frames.length - 1) { if (!S.live || S.ended) setPlaying(false); return; }
  show(S.shown + n);
}

function load(snap) {
  S.info = snap.info; S.reset = snap.reset;
  document.title = "scaleframe: " + (S.info.title || "run");
  $("title").textContent = S.info.title || "";
  if (S.info.goal_image) { $("goalimg").src = S.info.goal_image; }
  run(snap.static); run(snap.reset);
  S.live = !!S.info.live; S.ended = !!S.info.outcome;
  S.speed = Number(opts.speed || S.info.speed || 1);
  $("speed").value = String(S.speed);
  addFrames(snap.frames);
  if (opts.view === "overview") overview();
  else if (opts.view === "follow") { const p = viewer.scene_tree.find(["run", "robot"]).object.position;
                                     look(p.x, p.y, FOLLOW_OFFSET); S.anchor = [p.x, p.y]; }
  else if (!S.frames.length && FRAME_FIRST && firstView()) S.framed = 1;
  if (opts.frame !== undefined) {
    show(opts.frame === "last" ? S.frames.length - 1 : Number(opts.frame));
    setPlaying(opts.play === "1");
  } else if (S.live && !S.ended) {
    S.followLive = true; S.playing = true; $("play").textContent = "Pause";
    show(S.frames.length - 1);
  } else {
    show(0); setPlaying(opts.play !== "0");
  }
  $("live").textContent = S.live && !S.ended ? "● live" : "";
}
function connect() {
  const ws = new WebSocket("ws://" + location.host + "/ws?from=" + S.frames.length);
  ws.onmessage = (msg) => {
    const m = JSON.parse(msg.data);
    if (m.kind === "frames") addFrames(m.frames);
    else if (m.kind === "end") { S.info.outcome = m.outcome; S.ended = true; $("live").textContent = "";
                                 if (S.shown >= 0) show(S.shown); }
    else if (m.kind === "restart") location.reload();
  };
  ws.onclose = () => { $("live").textContent = S.ended ? "" : "disconnected"; };
}

$("play").onclick = () => { if (!S.playing && S.shown >= S.frames.length - 1) show(0); setPlaying(!S.playing); };
$("speed").onchange = (e) => { S.speed = Number(e.target.value); };
$("scrub").oninput = (e) => { setPlaying(false); show(Number(e.target.value)); };
$("follow").onchange = (e) => {
  S.follow = e.target.checked;
  if (S.follow && S.shown >= 0) {
    const p = S.frames[S.shown].hud.pose;
    if (p) { look(p[0], p[1], FOLLOW_OFFSET); S.anchor = [p[0], p[1]]; viewer.set_dirty(); }
  }
};
$("overview").onclick = overview;
$("golive").onclick = () => {
  S.followLive = true; S.playing = true; $("play").textContent = "Pause"; show(S.frames.length - 1);
};
// a window that changes size (a browser also settles its size after the page starts) is framed again,
// until the user moves the camera
window.addEventListener("resize", () => { if (S.framed && !S.touched && FRAME_FIRST) firstView(); });
document.addEventListener("keydown", (e) => { if (e.code === "Space") { e.preventDefault(); $("play").click(); } });
requestAnimationFrame(tick);

if (typeof EMBEDDED !== "undefined" && EMBEDDED !== null) load(EMBEDDED);
else fetch("snapshot").then(r => r.json()).then(snap => { load(snap); connect(); });
"""


# sizes (m) the page keeps visible from afar: the robot's drawn box (scene.robot_mesh) and the goal's knob
_SIZES = f"const ROBOT_DRAWN_M = {1.5 * SCOUT_SIZE[0]:.3f}, GOAL_KNOB_M = {GOAL_KNOB_M};\n"


def _body(title: str) -> str:
    legend = "".join(f'<span><i style="background:#{c:06x}"></i>{html.escape(name)}</span>' for name, c in _LEGEND)
    speeds = "".join(f'<option value="{s}">{s}x</option>' for s in ("0.25", "0.5", "1", "2", "4", "8", "16"))
    return f"""<div id="meshcat-pane"></div>
<div id="hud">
  <div><b id="title">{html.escape(title)}</b></div>
  <div class="imgs">
    <figure><img id="cam" alt=""><figcaption>camera</figcaption></figure>
    <figure><img id="nodeimg" alt=""><figcaption id="nodecap">localized node</figcaption></figure>
    <figure><img id="goalimg" alt=""><figcaption>goal</figcaption></figure>
  </div>
  <div id="status"></div>
  <table id="facts"></table>
  <div id="legend">{legend}</div>
</div>
<div id="bar">
  <button id="play">Play</button>
  <label>speed <select id="speed">{speeds}</select></label>
  <input type="range" id="scrub" min="0" max="0" value="0">
  <span id="tlabel"></span>
  <label><input type="checkbox" id="follow" checked> follow robot</label>
  <button id="overview">overview</button>
  <button id="golive">live</button>
  <span id="live"></span>
</div>"""


def _safe_json(value: Any) -> str:
    # inside <script>, "</" would end the element early
    return json.dumps(value, separators=(",", ":")).replace("</", "<\\/")


def render_page(title: str, recording: Recording | None = None, speed: float | None = None) -> str:
    """The page; with ``recording`` it is self-contained (viewer script and data inline)."""
    head = f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>' \
           f"<style>{_STYLE}</style></head><body>\n{_body(title)}\n"
    if recording is None:
        return head + '<script src="static/main.min.js"></script>\n' \
            f"<script>const EMBEDDED = null;\n{_SIZES}{_SCRIPT}</script>\n</body></html>\n"
    snap = recording.snapshot()
    snap["info"] = {**snap["info"], "live": False, **({"speed": speed} if speed is not None else {})}
    viewer_js = VIEWER_JS.read_text(encoding="utf-8").replace("</script", "<\\/script")
    return head + f"<script>{viewer_js}</script>\n" \
        f"<script>const EMBEDDED = {_safe_json(snap)};\n{_SIZES}{_SCRIPT}</script>\n</body></html>\n"


def write_static_html(recording: Recording, path: str | Path, speed: float | None = None) -> Path:
    """Write a page that plays the recording with no server and no network (open it as a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(render_page(recording.info.get("title", "scaleframe run"), recording, speed), encoding="utf-8")
    tmp.replace(path)
    return path
